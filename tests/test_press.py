"""``fistd.policies.Press``: human-like sampling that presses regions of interest (Section IV-A) —
a poke per region, then moves that stay on the surface around it."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd import table2
from fistd.agents.evaluation import evaluate
from fistd.policies import Press, make_policy, step_policy


def _episode(object_id: str, touches: int, seed: int, env_seed: int):
    """Per step: the mode asked, the contacts it added and their points; plus the env."""
    env = gym.make(
        "fistd/TactileExplore-v0", object_id=object_id, max_touches=touches, observe_variance=False
    )
    policy = make_policy("press", touches, seed=seed)
    obs, _ = env.reset(seed=env_seed)
    policy.reset()
    steps, seen = [], 0
    for _ in range(touches):
        mode, action = policy.act(obs)
        obs, _, terminated, truncated, info = env.unwrapped.step_as(mode, action)
        points = env.unwrapped.tactile_cloud()["points"]
        steps.append((mode, points[seen:]))
        seen = len(points)
        if terminated or truncated:
            break
    return steps, info, env


def test_one_poke_per_region_then_its_rubs():
    policy = Press(22, rubs=10, seed=0)
    assert policy.regions == 2  # ceil(22 / 11)
    assert Press(23, rubs=10).regions == 3
    steps, info, _ = _episode("025_mug", 22, seed=0, env_seed=3)
    assert [m for m, _ in steps] == (["poke"] + ["move"] * 10) * 2
    assert info["touches"] == 22  # every action, poke or move, is one touch of the budget


def test_rubbing_stays_on_the_pressed_region():
    # Pushing into the surface keeps the probe in contact: most moves sense contacts, all near the
    # region's poke. A sign error (pushing out of the surface) would sense nothing after the poke.
    for object_id in ("025_mug", "006_mustard_bottle"):
        steps, _, _ = _episode(object_id, 33, seed=1, env_seed=5)
        for start in range(0, 33, 11):
            poke, rubs = steps[start], steps[start + 1 : start + 11]
            assert len(poke[1]) == 1, "the poke aims at the region and meets the object"
            touching = [pts for _, pts in rubs if len(pts)]
            assert len(touching) >= 8, f"{object_id}: only {len(touching)} of 10 rubs touched"
            far = max(np.linalg.norm(pts - poke[1][0], axis=1).max() for pts in touching)
            assert 0.02 < far < 0.08, f"{object_id}: the rubs reached {far:.3f} m from the poke"


def test_a_probe_that_slid_off_heads_back_to_the_nearest_contact():
    policy = Press(11, rubs=10, seed=0)
    obs = {
        "points": np.array([[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.0]], np.float32),
        "normals": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], np.float32),
        "mask": np.array([1.0, 1.0, 0.0], np.float32),
        "probe": np.array([0.0, 0.32, 0.0], np.float32),
    }
    policy.act(obs)  # the poke
    mode, move = policy.act(obs)  # on the surface (gap 0.02): into it, against the nearest normal
    assert mode == "move" and move[1] == pytest.approx(-policy.push, abs=1e-6)
    off = dict(obs, probe=np.array([0.0, 0.4, 0.0], np.float32))  # gap 0.1 > 1.5 × 0.02
    mode, move = policy.act(off)
    np.testing.assert_allclose(move, [0.0, -1.0, 0.0], atol=1e-6)


def test_press_repeats_per_seed_and_is_not_a_plain_callable():
    a, _, _ = _episode("037_scissors", 22, seed=2, env_seed=7)
    b, _, _ = _episode("037_scissors", 22, seed=2, env_seed=7)
    c, _, _ = _episode("037_scissors", 22, seed=3, env_seed=7)
    np.testing.assert_array_equal(np.concatenate([p for _, p in a]), np.concatenate([p for _, p in b]))
    assert not np.array_equal(np.concatenate([p for _, p in a])[:3], np.concatenate([p for _, p in c])[:3])
    with pytest.raises(TypeError, match="step_policy"):
        make_policy("press", 8)({})
    with pytest.raises(ValueError, match="push in"):
        Press(8, push=1.5)


def test_step_policy_routes_modes_and_plain_policies():
    env = gym.make("fistd/TactileExplore-v0", object_id="025_mug", max_touches=4, observe_variance=False)
    obs, _ = env.reset(seed=0)
    spread = make_policy("spread", 4, seed=0)
    _, _, _, _, info = step_policy(env, spread, obs)
    assert info["touches"] == 1


def test_the_harness_and_table2_take_press():
    result = evaluate("press", reward="coverage", touches=11, episodes=2, objects=["025_mug"])
    # one poke and ten rubs: a pressing move senses several contacts, a poke one
    assert result["mean"]["contacts"] > 11
    spread, _, _ = table2.clouds("025_mug", 22, seed=0)
    press, _, _ = table2.clouds("025_mug", 22, seed=0, policy="press")
    assert len(press["points"]) > 2 * len(spread["points"])
