"""Sizes and inputs at the edges: refused with an error that names the limit, never an allocation
that kills the process, and the cheaper path for big incremental updates."""

import time

import fistd
import gymnasium as gym
import numpy as np
import pytest


def test_a_gp_too_large_for_memory_is_refused():
    x = np.random.default_rng(0).uniform(size=(100_000, 3))
    with pytest.raises(ValueError, match=r"100000 training points needs .* GB.*limit is 16384"):
        fistd.GaussianProcess(x, np.zeros(len(x)))


def test_a_ugpis_grid_too_fine_is_refused():
    p = np.random.default_rng(0).uniform(size=(50, 3))
    with pytest.raises(ValueError, match=r"grid_divisions = 60 makes 226981 .*valid: grid_divisions <= 24"):
        fistd.UGPIS(p, grid_divisions=60).fit()


def test_a_vanishing_lengthscale_is_refused():
    x = np.random.default_rng(0).uniform(size=(20, 3))
    with pytest.raises(ValueError, match=r"lengthscale must be in \[1e-12, 1e12\]"):
        fistd.GaussianProcess(x, np.zeros(20), lengthscale=1e-160)


def test_huge_workspaces_are_refused(tmp_path):
    with pytest.raises(ValueError, match="workspace_radius .* at most 5"):
        gym.make("fistd/TactileExplore-v0", workspace_radius=1e6)
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / "box100m.stl"
    trimesh.creation.box((100.0, 100.0, 100.0)).export(path)
    big = fistd.objects.load_file(path, 10.0)
    with pytest.raises(ValueError, match="limit is 5 m .*metres"):
        gym.make("fistd/TactileExplore-v0", object_id=big, reward="grasp")
    # ... and the env keeps working for a sane object.
    env = gym.make("fistd/TactileExplore-v0")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))


def test_big_incremental_updates_are_no_slower_than_a_refit():
    """A block of 1,000 new points once took 7x a fresh fit (0.78 s vs 0.11 s); now the block
    update refits when that is cheaper, and both give the same GP."""
    rng = np.random.default_rng(1)
    base = rng.uniform(-0.1, 0.1, (60, 3))
    more = rng.uniform(-0.1, 0.1, (1_000, 3))
    inc = fistd.UGPIS(base).fit()
    t = time.perf_counter()
    inc.add_observations(more)
    t_inc = time.perf_counter() - t
    t = time.perf_counter()
    ref = fistd.UGPIS(np.concatenate([base, more]), bounds=inc.bounds).fit()
    t_fit = time.perf_counter() - t
    assert t_inc < 3.0 * t_fit + 0.05, (t_inc, t_fit)
    q = rng.uniform(-0.1, 0.1, (200, 3))
    np.testing.assert_allclose(inc.predict(q)[0], ref.predict(q)[0], atol=1e-6)


def test_a_workspace_the_object_reaches_out_of_is_refused():
    with pytest.raises(ValueError, match=r"workspace_radius = 0.0200 m is too small.*valid: >= 0\.\d+ m"):
        gym.make("fistd/TactileExplore-v0", workspace_radius=0.02)
    env = gym.make("fistd/TactileExplore-v0")  # the default fits, and so does that radius given
    r = env.unwrapped.workspace_radius
    gym.make("fistd/TactileExplore-v0", workspace_radius=r).reset(seed=0)
