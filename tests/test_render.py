"""``render_mode="rgb_array"``: frames drawn by the Rust rasteriser, checked against an independent
projection of the mesh, and recorded by Gymnasium's ``RecordVideo`` and SB3's ``VecVideoRecorder``."""

import math

import fistd
import gymnasium as gym
import numpy as np
import pytest
from fistd.policies import SpreadPokes

BACKGROUND = np.array([0.11, 0.12, 0.14]) * 255


def explored(object_id="025_mug", touches=12, **kw):
    env = gym.make(
        "fistd/TactileExplore-v0", object_id=object_id, render_mode="rgb_array", max_touches=touches, **kw
    )
    obs, info = env.reset(seed=2)
    policy = SpreadPokes(touches, seed=0)
    for _ in range(touches - 1):
        obs, *_, info = env.step(policy(obs))
    return env, info


def camera_projection(points, r, width=320, height=240, azimuth=0.6, elevation=0.45, fov=0.7):
    """The scene's camera (src/render/scene.rs) written out again with numpy."""
    d = np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    half = 0.5 * fov * min(width / height, 1.0)
    eye = d * 1.08 * r / math.sin(half)
    fwd = -d
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    focal = 0.5 * height / math.tan(0.5 * fov)
    rel = points - eye
    depth = rel @ fwd
    return 0.5 * width + focal * (rel @ right) / depth, 0.5 * height - focal * (rel @ up) / depth


def test_frames_show_the_object_where_its_mesh_projects():
    env, info = explored()
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    mesh = fistd.objects.load("025_mug")
    pose = info["object_pose"]
    from scipy.spatial.transform import Rotation

    world = Rotation.from_quat(pose[3:]).apply(mesh.vertices) + pose[:3]
    u, v = camera_projection(world, env.unwrapped.workspace_radius)
    env.unwrapped.render_options = {"show_object": False}
    # The object's pixels: where the frame changes when the object is not drawn.
    ys, xs = np.nonzero((img != env.render()).any(axis=-1))
    assert len(xs) > 500
    # Every object pixel lies within the projected vertices' bounding box (2 px slack) ...
    assert xs.min() >= u.min() - 2 and xs.max() <= u.max() + 2
    assert ys.min() >= v.min() - 2 and ys.max() <= v.max() + 2
    # ... and the object fills a good share of it (a mug is no thin frame).
    box = (u.max() - u.min()) * (v.max() - v.min())
    assert len(xs) > 0.3 * box


def test_the_concealed_setting_hides_the_object_but_shows_the_contacts():
    env, _ = explored(render_options={"show_object": False})
    img = env.render().astype(float)
    env.unwrapped.render_options = {}
    shown = env.render().astype(float)
    assert (img != shown).any(axis=-1).sum() > 500
    red = (img[..., 0] > 150) & (img[..., 1] < 90)
    assert red.sum() >= 10  # contacts
    env2, _ = explored()
    np.testing.assert_array_equal(shown, env2.render())  # deterministic


def test_render_options_are_checked():
    with pytest.raises(ValueError, match="unknown render_options.*width"):
        gym.make("fistd/TactileExplore-v0", render_mode="rgb_array", render_options={"widht": 10})
    with pytest.raises(ValueError, match="render_mode 'ansi'.*rgb_array"):
        fistd.TactileExploreEnv(render_mode="ansi")
    env, _ = explored(render_options={"width": 8})
    with pytest.raises(ValueError, match="16..=4096"):
        env.render()
    env.unwrapped.render_options = {"width": 64, "height": 48, "show_variance": True}
    assert env.render().shape == (48, 64, 3)


def test_record_video_writes_an_episode(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.make("fistd/TactileExplore-v0", render_mode="rgb_array", max_touches=8)
    env = gym.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_sb3_vec_video_recorder_writes_frames(tmp_path):
    pytest.importorskip("moviepy")
    from fistd.agents.sb3 import make_sb3_vec_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecVideoRecorder

    for name, venv in [
        ("native", make_sb3_vec_env(2, seed=0, render_mode="rgb_array", max_touches=6)),
        ("dummy", make_vec_env("fistd/TactileExplore-v0", n_envs=2, seed=0, env_kwargs={"max_touches": 6})),
    ]:
        rec = VecVideoRecorder(
            venv, str(tmp_path / name), record_video_trigger=lambda s: s == 0, video_length=10
        )
        rec.reset()
        for _ in range(12):
            rec.step(np.stack([rec.action_space.sample() for _ in range(2)]))
        rec.close()
        videos = list((tmp_path / name).glob("*.mp4"))
        assert len(videos) == 1 and videos[0].stat().st_size > 1000, name
