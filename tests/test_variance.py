"""The variance observation is an uncertainty that falls as you touch (the occupancy GP conditioned
on the sensed points), ``reward="variance"`` is its information gain, and ``MaxVariance`` pokes
through the most uncertain cell."""

import math

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd.policies import MaxVariance, RandomPokes, SpreadPokes, poke_through


def decode_poke(a):
    """The env's poke decoding (src/env/action.rs), written out independently: side u, aim point q."""
    az, el = math.pi * a[0], math.pi / 2 * a[1]
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    e1 = np.cross([0, 0, 1.0], u)
    e1 = e1 / np.linalg.norm(e1) if np.linalg.norm(e1) > 1e-9 else np.array([1.0, 0, 0])
    e2 = np.cross(u, e1)
    aim = np.array(a[2:4], np.float64)
    if np.linalg.norm(aim) > 1:
        aim = aim / np.linalg.norm(aim)
    return u, 0.8 * (aim[0] * e1 + aim[1] * e2)


@pytest.mark.parametrize(
    "object_id,mode,touches",
    [("025_mug", "poke", 96), ("011_banana", "poke", 64), ("037_scissors", "move", 96)],
)
def test_variance_never_rises_and_its_reward_is_non_negative(object_id, mode, touches):
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id=object_id,
        action_mode=mode,
        reward="variance",
        max_touches=touches,
    )
    obs, _ = env.reset(seed=4)
    assert np.all(obs["variance"] == 1.0)  # the prior before any touch
    policy = SpreadPokes(touches, seed=1) if mode == "poke" else None
    rng = np.random.default_rng(0)
    prev, total, done = obs["variance"], 0.0, False
    while not done:
        if policy is not None:
            a = policy(obs)
        else:
            p = obs["probe"].astype(np.float64)
            inward = -p / max(np.linalg.norm(p), 1e-9)
            t = rng.normal(size=3)
            t -= t.dot(inward) * inward
            a = (0.6 * inward + 0.8 * t / np.linalg.norm(t)).astype(np.float32)
        obs, r, term, trunc, _ = env.step(a)
        assert r >= 0.0
        assert np.all(obs["variance"] <= prev), "a touch raised the variance of some cell"
        prev, total, done = obs["variance"], total + r, term or trunc
    assert 0.0 < total <= 1.0
    assert obs["variance"].sum() < obs["variance"].size


def test_poke_through_inverts_the_env_decoding():
    rng = np.random.default_rng(3)
    for _ in range(200):
        side = rng.normal(size=3)
        side /= np.linalg.norm(side)
        q = rng.normal(size=3)
        q -= q.dot(side) * side
        q *= rng.uniform(0, 0.8) / np.linalg.norm(q)
        u, aim = decode_poke(poke_through(side, q))
        np.testing.assert_allclose(u, side, atol=1e-5)
        np.testing.assert_allclose(aim, q, atol=1e-5)


def test_max_variance_pokes_through_the_most_uncertain_cell():
    env = gym.make("fistd/TactileExplore-v0", object_id="025_mug", max_touches=8)
    obs, _ = env.reset(seed=0)
    policy = MaxVariance(seed=0)
    for _ in range(6):
        obs, *_ = env.step(SpreadPokes(8, seed=2)(obs))
    var = obs["variance"]
    g = var.shape[0]
    a = policy(obs)
    u, q = decode_poke(a)
    # The line {q + s u} passes within half a cell of a cell that is (nearly) the most uncertain.
    c = -1.0 + (np.arange(g) + 0.5) * 2.0 / g
    cells = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    off = cells - q
    dist = np.linalg.norm(off - (off @ u)[:, None] * u, axis=1)
    inside = np.linalg.norm(cells, axis=1) < 1 - 1 / g
    on_line = (dist < 1e-4) & inside
    assert on_line.any()
    assert var.reshape(-1)[on_line].max() >= var.reshape(-1)[inside].max() - policy.tolerance - 1e-6


def test_max_variance_lowers_the_uncertainty_faster_than_random_pokes():
    def remaining(policy, seed):
        env = gym.make("fistd/TactileExplore-v0", object_id="006_mustard_bottle", max_touches=16)
        obs, _ = env.reset(seed=seed)
        policy.reset()
        for _ in range(16):
            obs, *_ = env.step(policy(obs))
        return obs["variance"].sum()

    mv = np.mean([remaining(MaxVariance(seed=s), s) for s in range(4)])
    rnd = np.mean([remaining(RandomPokes(seed=s), s) for s in range(4)])
    assert mv < rnd


def test_max_variance_needs_the_variance_observation():
    env = gym.make("fistd/TactileExplore-v0", observe_variance=False)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="observe_variance"):
        MaxVariance()(obs)


def test_the_field_is_the_gp_of_the_sensed_points():
    """The observed variance equals scikit-learn's GP on ``variance_points()`` (same RBF kernel,
    lengthscale 2R/10, output scale 0.25, noise 0.01), at every cell."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    env = gym.make("fistd/TactileExplore-v0", object_id="011_banana", variance_grid=8, max_touches=20)
    obs, _ = env.reset(seed=2)
    policy = SpreadPokes(20, seed=3)
    for _ in range(20):
        obs, *_ = env.step(policy(obs))
    pts = env.unwrapped.variance_points()
    x = np.concatenate([pts["contacts"], pts["free"]])
    y = np.r_[np.ones(len(pts["contacts"])), np.zeros(len(pts["free"]))]
    r = env.unwrapped.workspace_radius
    kernel = ConstantKernel(0.25, "fixed") * RBF(2 * r / 10, "fixed")
    gp = GaussianProcessRegressor(kernel, alpha=0.01, optimizer=None).fit(x, y)
    c = -r + (np.arange(8) + 0.5) * 2 * r / 8
    q = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    _, std = gp.predict(q, return_std=True)
    np.testing.assert_allclose(obs["variance"].reshape(-1), std**2 / 0.25, atol=2e-5)
