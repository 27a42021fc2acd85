"""The value types pickle, and a custom mesh reaches vector-env workers."""

import copy
import pickle

import fistd
import gymnasium as gym
import numpy as np
import pytest
import trimesh
from fistd.objects import from_arrays


def sphere(radius: float, name: str) -> fistd.objects.Mesh:
    ico = trimesh.creation.icosphere(2, radius)
    return from_arrays(ico.vertices, ico.faces, 0.1, name)


def roundtrip(x):
    return pickle.loads(pickle.dumps(x))


def test_meshes_pickle_bit_for_bit():
    for m in [fistd.objects.load("025_mug"), sphere(0.03, "ball")]:
        c = roundtrip(m)
        np.testing.assert_array_equal(c.vertices, m.vertices)
        np.testing.assert_array_equal(c.faces, m.faces)
        np.testing.assert_array_equal(c.inertia, m.inertia)
        assert (c.name, c.mass, c.mass_source, c.volume, c.area, c.radius, c.original_origin) == (
            m.name,
            m.mass,
            m.mass_source,
            m.volume,
            m.area,
            m.radius,
            m.original_origin,
        )
        assert c.repairs == m.repairs


def test_grasps_and_trials_pickle():
    mesh = fistd.objects.load("005_tomato_soup_can")
    pose = np.array([0, 0, 0.1, 0, 0, 0, 1.0])
    points, normals = fistd.grasp.model_cloud(mesh, pose, n=800, seed=0)
    grasp = fistd.grasp.detect(points, normals)[0]
    c = roundtrip(grasp)
    for k in ("pose", "opening", "depth", "roll", "offset", "score", "alpha", "beta", "interest_point"):
        assert getattr(c, k) == getattr(grasp, k), k
    np.testing.assert_array_equal(c.contacts, grasp.contacts)
    np.testing.assert_array_equal(c.contact_normals, grasp.contact_normals)
    hand = roundtrip(fistd.grasp.Grasp([0, 0, 0.1, 0, 0, 0, 1], 0.5))
    assert hand.interest_point == -1 and np.isnan(hand.score)
    result = fistd.grasp.trial(mesh, pose, grasp)
    r = roundtrip(result)
    assert (r.success, r.displacement, r.rotation, r.contacts, r.closed_angles, r.final_pose) == (
        result.success,
        result.displacement,
        result.rotation,
        result.contacts,
        result.closed_angles,
        result.final_pose,
    )
    np.testing.assert_array_equal(r.trajectory, result.trajectory)
    # The trajectory replays the trial: from the start pose to the final one, 0.02 s apart over
    # the 0.4 s of closing and the 1 s of holding.
    traj = result.trajectory
    assert traj.shape == (1 + round(0.4 / 0.02) + round(1.0 / 0.02), 7)
    np.testing.assert_allclose(traj[0], pose, atol=1e-12)
    np.testing.assert_allclose(traj[-1], result.final_pose, atol=1e-12)
    # The pickled grasp runs the same trial (the physics is deterministic).
    assert fistd.grasp.trial(mesh, pose, c).final_pose == result.final_pose


def test_gaussian_processes_pickle_with_their_grid():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (40, 3))
    gp = fistd.GaussianProcess(x, np.sin(x).sum(1), lengthscale=0.7, noise=0.01)
    grid = rng.uniform(-1, 1, (30, 3))
    gp.set_variance_grid(grid)
    gp.update([3, 7], rng.uniform(-1, 1, (5, 3)), np.zeros(5))
    c = roundtrip(gp)
    q = rng.uniform(-1, 1, (50, 3))
    for a, b in zip(gp.predict(q), c.predict(q), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(c.grid_variance(), gp.grid_variance(), atol=1e-12)
    hyper = ("lengthscale", "outputscale", "noise", "mean")
    assert [getattr(c, k) for k in hyper] == [getattr(gp, k) for k in hyper]


def test_recognizers_pickle():
    r = fistd.recognition.Recognizer()
    c = roundtrip(r)
    mesh = fistd.objects.load("011_banana")
    p, n = fistd.grasp.model_cloud(mesh, [0, 0, 0, 0, 0, 0, 1], n=64, seed=1)
    np.testing.assert_array_equal(c.classify(p, n), r.classify(p, n))
    assert c.classes == r.classes


def test_envs_pickle_as_their_arguments_and_custom_meshes_reach_workers():
    ball = sphere(0.04, "ball")
    kw = dict(object_id=ball, max_touches=6, observe_variance=False)
    env = gym.make("fistd/TactileExplore-v0", **kw)
    env.reset(seed=3)
    env.step(env.action_space.sample())
    back = roundtrip(env)
    assert back.unwrapped.object_ids == ["ball"] and back.spec.id == env.spec.id
    with pytest.raises(RuntimeError):
        back.unwrapped.tactile_cloud()  # no episode travels with it: reset first

    def run(e, n=6):
        obs, _ = e.reset(seed=11)
        out = [obs["points"].copy()]
        rng = np.random.default_rng(5)
        for _ in range(n):
            obs, *_ = e.step(rng.uniform(-1, 1, 4).astype(np.float32))
            out.append(obs["points"].copy())
        return out

    for a, b in zip(run(env), run(back), strict=True):
        np.testing.assert_array_equal(a, b)
    # The custom mesh crosses to forked and spawned workers: gymnasium's AsyncVectorEnv pickles
    # each env factory; the workers' first episodes equal local ones seeded alike.
    for context in ("fork", "spawn"):
        venv = gym.vector.AsyncVectorEnv(
            [lambda: gym.make("fistd/TactileExplore-v0", **kw)] * 2, context=context
        )
        try:
            obs, _ = venv.reset(seed=[11, 12])
            local = gym.make("fistd/TactileExplore-v0", **kw)
            np.testing.assert_array_equal(obs["points"][1], local.reset(seed=12)[0]["points"])
            assert venv.get_attr("object_ids") == (["ball"], ["ball"])
        finally:
            venv.close()
    assert copy.deepcopy(env).unwrapped.object_ids == ["ball"]
