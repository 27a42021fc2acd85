"""The posterior verdict as a training reward (fistd.agents.posterior)."""

import fistd  # noqa: F401
import numpy as np
import pytest
from fistd.agents.posterior import vec_posterior_reward
from fistd.agents.sb3 import make_sb3_vec_env
from fistd.agents.sides import side_actions
from fistd.disambiguate import observed_cloud
from fistd.recognition import DEFAULT_WEIGHTS, Recognizer

OBJECTS = ["025_mug", "011_banana", "037_scissors"]
KW = dict(objects=OBJECTS, max_touches=8, n_max=8, observe_variance=False, reward={"recognition": 1.0})


def test_the_bonus_is_the_hypotheses_verdict_on_each_ended_episode_and_nothing_else():
    bare = make_sb3_vec_env(3, seed=11, **KW)
    wrapped = vec_posterior_reward(make_sb3_vec_env(3, seed=11, **KW), weight=0.5)
    bare.reset(), wrapped.reset()
    rec = Recognizer(DEFAULT_WEIGHTS)
    radius = bare.get_attr("workspace_radius")[0]
    acts = side_actions(16)
    verdicts = []
    for step in range(2 * KW["max_touches"]):  # two episodes per slot
        a = acts[[(step * 5 + k) % 16 for k in range(3)]]
        _, r_bare, d_bare, _ = bare.step(a)
        _, r, d, infos = wrapped.step(a)
        np.testing.assert_array_equal(d, d_bare)
        expected = r_bare.astype(np.float64)
        for i in np.flatnonzero(d):
            # the verdict computed here, independently: the top posterior weight names the true object
            h = rec.hypotheses(*observed_cloud(infos[i]["terminal_observation"], radius))
            v = float(h.object_ids[int(np.argmax(h.weights))] == infos[i]["object_id"])
            assert infos[i]["correct_posterior"] == v
            expected[i] += 0.5 * v
            verdicts.append(v)
        for i in np.flatnonzero(~d):
            assert "correct_posterior" not in infos[i]
        np.testing.assert_allclose(r, expected, atol=1e-6)
    assert len(verdicts) == 6 and 0 < sum(verdicts)  # the bonus was paid at least once


@pytest.mark.parametrize("weight", [0, -1.0, float("nan"), "1"])
def test_a_bad_weight_is_refused_with_what_is_valid(weight):
    with pytest.raises(ValueError, match="positive number"):
        vec_posterior_reward(make_sb3_vec_env(1, seed=0, **KW), weight=weight)


def test_only_fistd_envs_can_be_wrapped():
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    with pytest.raises(TypeError, match="TactileExplore"):
        vec_posterior_reward(DummyVecEnv([lambda: gym.make("CartPole-v1")]))


def test_it_wraps_sb3s_make_vec_env_too():
    # SB3's own helper (DummyVecEnv of gym.make envs, Monitor-wrapped): the same bonus, read
    # through get_attr and the infos SB3 fills in.
    from stable_baselines3.common.env_util import make_vec_env

    kw = dict(KW, objects=OBJECTS[:2], max_touches=6, n_max=6)
    bare = make_vec_env("fistd/TactileExplore-v0", n_envs=2, seed=3, env_kwargs=kw)
    wrapped = vec_posterior_reward(make_vec_env("fistd/TactileExplore-v0", n_envs=2, seed=3, env_kwargs=kw))
    bare.reset(), wrapped.reset()
    acts = side_actions(8)
    ended = 0
    for step in range(6):
        a = acts[[step, 7 - step]]
        _, rb, _, _ = bare.step(a)
        _, r, d, infos = wrapped.step(a)
        bonus = [infos[i].get("correct_posterior", 0.0) for i in range(2)]
        np.testing.assert_allclose(r - rb, bonus, atol=1e-6)
        ended += int(d.sum())
    assert ended == 2 and all("correct_posterior" in i for i in infos)
