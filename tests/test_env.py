"""fistd/TactileExplore-v0: Gymnasium and SB3 conformance, determinism, errors and rewards."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
import trimesh
from fistd import objects
from fistd.policies import SpreadPokes
from gymnasium.utils.env_checker import check_env


def make(**kw):
    return gym.make("fistd/TactileExplore-v0", **kw)


@pytest.mark.parametrize("mode", ["poke", "move"])
def test_gymnasium_checker_passes(mode):
    env = make(action_mode=mode, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("mode", ["poke", "move"])
def test_sb3_checker_passes(mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check

    sb3_check(make(action_mode=mode).unwrapped, warn=True)


def test_ppo_trains_a_few_thousand_steps():
    from stable_baselines3 import PPO

    env = make(max_touches=16, n_max=64)
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=512,
        batch_size=128,
        n_epochs=2,
        seed=0,
        verbose=0,
        device="cpu",
    )
    model.learn(total_timesteps=2048)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)


def rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return out, info


@pytest.mark.parametrize("mode,dim", [("poke", 4), ("move", 3)])
def test_same_seed_and_actions_give_identical_observations(mode, dim):
    actions = np.random.default_rng(0).uniform(-1, 1, (20, dim)).astype(np.float32)
    a, ia = rollout(make(action_mode=mode), 7, actions)
    b, ib = rollout(make(action_mode=mode), 7, actions)
    np.testing.assert_array_equal(ia["object_pose"], ib["object_pose"])
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    c, ic = rollout(make(action_mode=mode), 8, actions)
    assert not np.array_equal(ia["object_pose"], ic["object_pose"])


def test_pose_offset_and_rotation_are_drawn_within_bounds():
    env = make()
    qs = []
    for s in range(200):
        _, info = env.reset(seed=s)
        p = info["object_pose"]
        assert np.linalg.norm(p[:3]) <= 0.02 + 1e-12
        assert np.linalg.norm(p[3:]) == pytest.approx(1.0)
        qs.append(p[3:])
    # Uniform SO(3): E[R z] = 0, so the rotated z axes average near the origin.
    z = np.array([trimesh.transformations.quaternion_matrix(np.roll(q, 1))[:3, 2] for q in qs])
    assert np.linalg.norm(z.mean(axis=0)) < 0.15
    fixed = make(random_rotation=False, max_offset=0.0)
    _, info = fixed.reset(seed=3)
    np.testing.assert_allclose(info["object_pose"], [0, 0, 0, 0, 0, 0, 1])


def test_nan_action_raises_and_env_keeps_working():
    env = make()
    env.reset(seed=0)
    before = env.unwrapped.tactile_cloud()["points"].copy()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0], np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0, 0, 0], np.float32))
    with pytest.raises(ValueError, match=r"shape \(4,\), got \(3,\)"):
        env.step(np.zeros(3, np.float32))
    np.testing.assert_array_equal(env.unwrapped.tactile_cloud()["points"], before)
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert info["n_contacts"] == 1  # straight down through the centre always meets the mug


def test_out_of_range_actions_are_clipped():
    a = np.array([0.3, 0.9, 0.2, -0.4], np.float32)
    big = a * np.array([1, 5, 1, 1], np.float32)  # elevation 4.5 clips to 1
    e1, e2 = make(), make()
    e1.reset(seed=2)
    e2.reset(seed=2)
    o1, *_ = e1.step(np.clip(big, -1, 1))
    o2, *_ = e2.step(big)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])


def test_budget_truncates_and_coverage_reward_sums_to_coverage():
    env = make(max_touches=12)
    env.reset(seed=5)
    policy = SpreadPokes(12, seed=0)
    total, steps = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(policy())
        total += r
        steps += 1
        assert r >= 0
        if trunc:
            break
    assert steps == 12 and not term
    assert obs["budget"][0] == pytest.approx(1.0)
    assert total == pytest.approx(info["coverage"])
    assert 0.05 < info["coverage"] < 1.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, np.float32))
    env.reset(seed=6)
    env.step(np.zeros(4, np.float32))


def test_coverage_matches_an_independent_trimesh_computation():
    env = make(object_id="024_bowl", max_touches=24)
    _, info = env.reset(seed=3)
    policy = SpreadPokes(24, seed=1)
    for _ in range(24):
        *_, info = env.step(policy())
    cloud = env.unwrapped.tactile_cloud()
    mesh = objects.load("024_bowl")
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pose = info["object_pose"]
    R = trimesh.transformations.quaternion_matrix(np.roll(pose[3:], 1))[:3, :3]
    local = (cloud["points"] - pose[:3]) @ R  # world -> object frame
    # Independent estimate: dense area-uniform samples of the surface, share within 1 cm.
    samples, _ = trimesh.sample.sample_surface(tm, 200_000, seed=0)
    d = np.min(np.linalg.norm(samples[:, None, :] - local[None, :, :], axis=2), axis=1)
    share = np.mean(d <= 0.01)
    assert info["coverage"] == pytest.approx(share, abs=0.01)


def test_observation_frame_and_padding():
    env = make()
    obs, _ = env.reset(seed=0)
    assert obs["mask"].sum() == 0 and not obs["points"].any()
    policy = SpreadPokes(10, seed=0)
    for _ in range(10):
        obs, *_, info = env.step(policy())
    n = info["n_contacts"]
    assert obs["mask"].sum() == n
    cloud = env.unwrapped.tactile_cloud()
    R = env.unwrapped.workspace_radius
    np.testing.assert_allclose(obs["points"][:n] * R, cloud["points"], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(obs["normals"][:n], axis=1), 1.0, atol=1e-5)
    assert not obs["points"][n:].any()


def test_buffer_keeps_an_even_subset_in_move_mode():
    env = make(action_mode="move", n_max=16, max_touches=300)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        probe = obs["probe"]
        a = -probe / max(np.linalg.norm(probe), 1e-6) + rng.normal(0, 0.6, 3)
        obs, *_, info = env.step(np.clip(a, -1, 1).astype(np.float32))
    assert info["n_contacts"] > 16
    assert obs["mask"].sum() == 16
    kept = obs["points"] * env.unwrapped.workspace_radius
    all_pts = env.unwrapped.tactile_cloud()["points"]
    # Every kept row is a real contact, and the kept set is spread wider than the last 16 arrivals.
    dist = np.linalg.norm(all_pts[None] - kept[:, None], axis=2).min(axis=1)
    assert dist.max() < 1e-6

    def min_spacing(p):
        d = np.linalg.norm(p[None] - p[:, None], axis=2) + np.eye(len(p)) * 1e9
        return d.min()

    assert min_spacing(kept) > min_spacing(all_pts[-16:])


def test_objects_list_and_ycb_sampling_and_custom_meshes(tmp_path):
    env = make(objects=["025_mug", "011_banana"])
    seen = {env.reset(seed=s)[1]["object_id"] for s in range(20)}
    assert seen == {"025_mug", "011_banana"}
    _, info = env.reset(seed=0, options={"object_id": "011_banana"})
    assert info["object_id"] == "011_banana"
    all_env = make(objects="ycb")
    assert len(all_env.unwrapped.object_ids) == 78
    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.08, 0.05, 0.03)).export(box)
    custom = make(object_id=objects.load_file(box, mass=0.2))
    _, info = custom.reset(seed=0)
    assert info["object_id"] == "box"
    with pytest.raises(KeyError, match="025_mug"):
        make(object_id="25_mug")
    with pytest.raises(ValueError, match="poke"):
        make(action_mode="fly")
    with pytest.raises(ValueError, match="coverage"):
        make(reward="fun")
    with pytest.raises(ValueError, match="probe_radius"):
        make(probe_radius=-1)


def test_observations_are_fresh_arrays():
    env = make()
    o1, _ = env.reset(seed=0)
    o2, *_ = env.step(np.zeros(4, np.float32))
    for k in o1:
        assert not np.shares_memory(o1[k], o2[k])


def test_wrong_shapes_and_options_are_refused_and_change_nothing():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4,\), got \(2, 2\)"):
        env.step(np.zeros((2, 2), np.float32))
    with pytest.raises(TypeError, match="must be a dict"):
        env.reset(options=[1, 2])
    with pytest.raises(ValueError, match="unknown reset options.*'object_id'"):
        env.reset(options={"objct_id": "025_mug"})
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    assert info["touches"] == 1


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(table="no"), "table must be True or False, got 'no'"),
        (dict(observe_variance="False"), "observe_variance must be True or False"),
        (dict(max_touches=-1), "max_touches must be a positive integer, got -1"),
        (dict(max_touches=1.5), "max_touches must be a positive integer, got 1.5"),
        (dict(n_max=-5), "n_max must be a positive integer"),
        (dict(variance_grid="8"), "variance_grid must be a positive integer"),
        (dict(render_options={"width": -1}), r"render_options\['width'\] must be a positive integer"),
        (dict(render_options={"depth": 3}), r"unknown render_options \['depth'\]"),
    ],
)
def test_arguments_of_the_wrong_kind_are_refused_not_coerced(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(**kwargs)


def test_custom_meshes_must_have_distinct_names():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    small = objects.from_arrays(box.vertices, box.faces, mass=0.1)
    large = objects.from_arrays(box.vertices * 2, box.faces, mass=0.3)
    with pytest.raises(ValueError, match=r"distinct ids; \['mesh'\].*name="):
        make(objects=[small, large])
    large = objects.from_arrays(box.vertices * 2, box.faces, mass=0.3, name="large_box")
    env = make(objects=[small, large])
    env.reset(seed=0, options={"object_id": "large_box"})
    assert env.unwrapped.current_mesh().name == "large_box"


def test_a_refused_reset_does_not_reseed():
    env, ref = make(objects=["025_mug", "011_banana"]), make(objects=["025_mug", "011_banana"])
    env.reset(seed=5)
    ref.reset(seed=5)
    with pytest.raises(KeyError, match="not a candidate"):
        env.reset(seed=7, options={"object_id": "no_such"})
    a, b = env.reset()[1], ref.reset()[1]
    assert a["object_id"] == b["object_id"]
    np.testing.assert_array_equal(a["object_pose"], b["object_pose"])


def test_a_deep_copy_owns_its_render_options_and_spaces():
    import copy

    env = make(render_mode="rgb_array", render_options={"width": 40, "height": 30}).unwrapped
    twin = copy.deepcopy(env)
    twin.render_options["width"] = 64
    ref = copy.deepcopy(env.action_space)
    ref.seed(1)
    env.action_space.seed(1)
    np.testing.assert_array_equal(env.action_space.sample(), ref.sample())
    twin.action_space.sample()  # a shared space would move the original's stream here
    np.testing.assert_array_equal(env.action_space.sample(), ref.sample())
    env.reset(seed=0)
    assert env.render().shape == (30, 40, 3)
    assert env.render_options == {"width": 40, "height": 30}
    assert twin.action_space is not env.action_space
