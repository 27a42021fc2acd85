"""Rewards as weighted terms: each term is what its docstring says, the weighted sum is the sum of
the terms, the per-episode sums are the stated closed forms, and never touching is not optimal."""

import math

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd.policies import RimPokes, SpreadPokes

OBJECTS = ["025_mug", "035_power_drill", "006_mustard_bottle"]


def episode(reward, seed=3, touches=12, object_id="035_power_drill", policy=None, **kw):
    env = gym.make(
        "fistd/TactileExplore-v0",
        objects=OBJECTS,
        reward=reward,
        max_touches=touches,
        observe_variance=False,
        **kw,
    )
    obs, info = env.reset(seed=seed, options={"object_id": object_id})
    policy = policy or SpreadPokes(touches, seed=1)
    rewards, infos = [], [info]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(policy(obs))
        rewards.append(r)
        infos.append(info)
        done = term or trunc
    return np.array(rewards), infos


def test_a_weighted_reward_is_the_sum_of_its_terms():
    terms = {"recognition": 0.7, "log_recognition": 0.2, "correct": 1.5, "coverage": 2.0, "touch_cost": 0.01}
    total, _ = episode(terms)
    parts = {k: episode(k)[0] for k in terms}
    np.testing.assert_allclose(total, sum(w * parts[k] for k, w in terms.items()), atol=1e-12)


def test_episode_sums_are_the_documented_closed_forms():
    k = 24  # the classifier's classes (its uniform start), not the env's candidates
    r, infos = episode("recognition")
    assert r.sum() == pytest.approx(infos[-1]["confidence"] - 1 / k, abs=1e-6)
    r, infos = episode("log_recognition")
    assert r.sum() == pytest.approx(math.log(max(infos[-1]["confidence"], 1e-4)) - math.log(1 / k), abs=1e-5)
    r, infos = episode("correct")
    assert np.all(r[:-1] == 0) and r[-1] == float(infos[-1]["correct"])
    r, _ = episode({"touch_cost": 0.05})
    np.testing.assert_allclose(r, -0.05)
    r, infos = episode("coverage")
    assert r.sum() == pytest.approx(infos[-1]["coverage"], abs=1e-9)


def test_bad_rewards_name_what_is_valid():
    with pytest.raises(ValueError, match=r"unknown reward \"recogniton\"; valid: .*\"log_recognition\""):
        gym.make("fistd/TactileExplore-v0", reward="recogniton")
    with pytest.raises(ValueError, match="finite"):
        gym.make("fistd/TactileExplore-v0", reward={"coverage": float("nan")})
    with pytest.raises(ValueError, match="at least one"):
        gym.make("fistd/TactileExplore-v0", reward={})
    with pytest.raises(TypeError, match="dict of names"):
        gym.make("fistd/TactileExplore-v0", reward=3)
    with pytest.raises(ValueError, match="confidence_threshold needs the classifier"):
        gym.make("fistd/TactileExplore-v0", reward="coverage", confidence_threshold=0.5)
    env = gym.make("fistd/TactileExplore-v0", reward={"coverage": 1.0, "recognition": 0.0})
    assert env.unwrapped.reward_terms == {"coverage": 1.0, "recognition": 0.0}


@pytest.mark.parametrize("reward", [{"recognition": 1.0, "correct": 1.0}, "coverage", "log_recognition"])
def test_never_touching_is_not_optimal(reward):
    """The policy that avoids the object earns less than spread-out pokes, on the same episodes.
    (Not so for "variance": sweeping free space is information too; docs/agents.md.)"""
    spread, rim = [], []
    for i, oid in enumerate(OBJECTS * 2):
        spread.append(episode(reward, seed=100 + i, object_id=oid, touches=16)[0].sum())
        rim.append(episode(reward, seed=100 + i, object_id=oid, touches=16, policy=RimPokes(seed=i))[0].sum())
    assert np.mean(spread) > np.mean(rim) + 0.02


def test_the_observed_probabilities_are_the_belief_the_recognition_reward_reads():
    from fistd.recognition.recognizer import SUPPORT_SET

    objects = ["024_bowl", "031_spoon", "032_knife"]
    kw = dict(objects=objects, max_touches=10, observe_variance=False)
    env = gym.make("fistd/TactileExplore-v0", reward="coverage", observe_probabilities=True, **kw)
    assert env.observation_space["probabilities"].shape == (len(SUPPORT_SET),)
    plain = gym.make("fistd/TactileExplore-v0", reward="recognition", **kw)
    assert "probabilities" not in plain.observation_space.spaces
    pol = SpreadPokes(10, seed=4)
    obs, info = env.reset(seed=4)
    plain.reset(seed=4)
    np.testing.assert_allclose(obs["probabilities"], 1 / len(SUPPORT_SET), rtol=1e-6)  # no contact yet
    confidences = []
    for _ in range(10):
        a = pol(obs)
        obs, _, _, _, info = env.step(a)
        _, r, _, _, plain_info = plain.step(a)
        p = obs["probabilities"]
        assert env.observation_space.contains(obs)
        assert p.sum() == pytest.approx(1.0, abs=1e-5)
        # In SUPPORT_SET order: the true class's entry is the env's confidence, the largest its top 1,
        # and a coverage-reward env's belief is the recognition-reward env's on the same touches.
        assert p[SUPPORT_SET.index(info["object_id"])] == pytest.approx(info["confidence"], rel=1e-6)
        assert SUPPORT_SET[int(np.argmax(p))] == info["top5"][0][0]
        assert info["confidence"] == pytest.approx(plain_info["confidence"], rel=1e-6)
        confidences.append(info["confidence"])
    assert max(confidences) > 0.5, "ten spread pokes must move the belief off uniform"
    vec = gym.make_vec("fistd/TactileExplore-v0", 2, reward="coverage", observe_probabilities=True, **kw)
    vobs, _ = vec.reset(seed=0)
    assert vobs["probabilities"].shape == (2, len(SUPPORT_SET))
    with pytest.raises(ValueError, match="not in the classifier's support set"):
        gym.make("fistd/TactileExplore-v0", object_id="002_master_chef_can", observe_probabilities=True)
