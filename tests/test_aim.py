"""Aim actions on the spread schedule (fistd.agents.aim): aiming at the centre is SpreadPokes
exactly (in the harness too, episode by episode), aiming at the contacts puts the env's poke line
through their centroid, bad actions are refused without losing the episode, and the SB3 VecEnv
form decodes each slot's action on that slot's own observation."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd.agents.aim import CENTRE, CONTACTS, MAX_OFFSET, AimSchedule, SpreadAim, aimed_poke, vec_spread_aim
from fistd.disambiguate import poke_lines
from fistd.policies import SpreadPokes, poke_action

KW = dict(objects=["031_spoon", "025_mug"], reward="coverage", max_touches=6, n_max=8, observe_variance=False)


def distance_to_line(point: np.ndarray, action: np.ndarray) -> float:
    """How far ``point`` (workspace units) is from the env's own line of a poke ``action``."""
    start, d, _ = (x[0] for x in poke_lines(action, 1.0))
    off = point - start
    return float(np.linalg.norm(off - (off @ d) * d))


def test_aiming_at_the_centre_is_spread_pokes():
    s = AimSchedule(16)
    s.start(np.random.default_rng(5))
    spread = SpreadPokes(16, seed=5)
    obs = {"mask": np.ones(3), "points": np.array([[0.3, 0.1, 0.0], [0.2, 0.2, 0.1], [0.4, 0.0, 0.1]])}
    for _ in range(16):
        np.testing.assert_allclose(s.decode(CENTRE, obs), spread(None), atol=1e-7)


@pytest.mark.parametrize("side", [(1.0, 0.0, 0.0), (0.0, 0.6, 0.8), (-0.48, 0.6, -0.64)])
def test_aiming_at_the_contacts_puts_the_poke_line_through_their_centroid(side):
    side = np.array(side) / np.linalg.norm(side)
    pts = np.array([[0.12, -0.05, 0.03], [0.18, 0.02, -0.04], [0.15, 0.09, 0.0], [9.0, 9.0, 9.0]])
    obs = {"mask": np.array([1.0, 1.0, 1.0, 0.0]), "points": pts}  # the padded row must not count
    centroid = pts[:3].mean(axis=0)
    a = aimed_poke(side, obs, CONTACTS)
    assert distance_to_line(centroid, a) < 1e-5
    assert distance_to_line(np.zeros(3), poke_action(side)) < 1e-5  # the centre aim, for contrast
    # with no contacts there is nothing to aim at: the centre
    np.testing.assert_array_equal(
        aimed_poke(side, {"mask": np.zeros(4), "points": pts}, CONTACTS), poke_action(side)
    )


def test_a_far_centroid_is_aimed_at_along_the_capped_offset():
    side = np.array([0.0, 0.0, 1.0])
    obs = {"mask": np.ones(1), "points": np.array([[3.0, 0.0, 0.5]])}
    a = aimed_poke(side, obs, CONTACTS)
    assert distance_to_line(np.array([MAX_OFFSET, 0.0, 0.0]), a) < 1e-5


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_the_wrapped_env_is_the_env_stepped_with_the_schedule():
    from gymnasium.utils.env_checker import check_env

    env = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW))
    check_env(env, skip_render_check=True)
    bare = gym.make("fistd/TactileExplore-v0", **KW)
    for seed, aims in ((11, [1, 1, 0, 1, 0, 1]), (12, [0, 1, 1, 1, 1, 1])):
        obs, _ = env.reset(seed=seed, options={"object_id": "031_spoon"})
        ref_obs, _ = bare.reset(seed=seed, options={"object_id": "031_spoon"})
        ref = AimSchedule(6)
        ref.start(np.random.default_rng([seed, 0xA1A1]))
        for k, aim in enumerate(aims):
            np.testing.assert_allclose(obs["plan"], ref.dirs[k], atol=1e-6)
            obs, r, term, trunc, _ = env.step(aim)
            ref_obs, ref_r, *_ = bare.step(ref.decode(aim, ref_obs))
            np.testing.assert_array_equal(obs["points"], ref_obs["points"])
            assert r == ref_r
        assert term or trunc
        np.testing.assert_array_equal(obs["plan"], np.zeros(3))


def test_bad_actions_are_refused_and_the_episode_goes_on():
    env = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (2, -1, 0.5, np.nan, [0, 1]):
        with pytest.raises(ValueError, match="one of 0 \\(centre\\), 1 \\(contacts\\); got"):
            env.step(bad)
    assert env.schedule.i == 0  # a refused action does not advance the schedule
    _, _, _, _, info = env.step(np.int64(1))
    assert info["touches"] == 1
    with pytest.raises(ValueError, match="action_mode='poke'"):
        SpreadAim(gym.make("fistd/TactileExplore-v0", action_mode="move", **KW))
    with pytest.raises(ValueError, match="wrap the env once"):
        SpreadAim(env)


def test_the_vec_form_decodes_each_slot_on_its_own_observation():
    from fistd.agents.sb3 import make_sb3_vec_env
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Recorder(VecEnvWrapper):  # the env actions the aim wrapper sends
        def step_async(self, actions):
            self.sent = np.array(actions)
            self.venv.step_async(actions)

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

    inner = Recorder(make_sb3_vec_env(2, seed=0, **KW))
    venv = vec_spread_aim(inner, seed=3)
    obs = venv.reset()
    refs = []
    for i in range(2):
        s = AimSchedule(6)
        s.start(np.random.default_rng([3, i, 0xA1A1]))
        refs.append(s)
    for step in range(6):
        np.testing.assert_allclose(obs["plan"], [r.dirs[step] for r in refs], atol=1e-6)
        aims = np.array([step % 2, 1])
        expected = [
            r.decode(a, {k: v[i] for k, v in obs.items()})
            for i, (r, a) in enumerate(zip(refs, aims, strict=True))
        ]
        obs, _, dones, infos = venv.step(aims)
        np.testing.assert_allclose(inner.sent, expected, atol=1e-7)
    assert dones.all()
    for info in infos:
        np.testing.assert_array_equal(info["terminal_observation"]["plan"], np.zeros(3))


def test_the_harness_pairs_an_aim_policy_with_spread_on_the_same_sides():
    """With the harness's seed as its schedule stream, aiming every poke at the centre gives
    spread's own episodes, row by row; aiming at the contacts changes some."""
    from fistd.agents.evaluation import LoadedPolicy, evaluate

    seed = 1_000_000

    def aim_policy(aim):
        return LoadedPolicy(
            f"aim {aim}", lambda obs: aim, lambda: None, wrap=lambda e: SpreadAim(e, schedule_seed=seed)
        )

    objects = ["031_spoon", "032_knife", "025_mug"]
    spread = evaluate("spread", "coverage", 8, 6, seed=seed, objects=objects)
    centre = evaluate(aim_policy(CENTRE), "coverage", 8, 6, seed=seed, objects=objects)
    contacts = evaluate(aim_policy(CONTACTS), "coverage", 8, 6, seed=seed, objects=objects)
    assert centre["per_episode"] == spread["per_episode"]
    assert contacts["per_episode"] != spread["per_episode"]


def test_the_aim_cost_is_taken_off_each_poke_aimed_at_existing_contacts():
    from fistd.agents.sb3 import make_sb3_vec_env

    plain = vec_spread_aim(make_sb3_vec_env(2, seed=0, **KW), seed=3)
    costly = vec_spread_aim(make_sb3_vec_env(2, seed=0, **KW), seed=3, aim_cost=0.25)
    obs, _ = plain.reset(), costly.reset()
    for step in range(6):
        aims = np.array([1, step % 2])
        had = obs["mask"].sum(axis=1) > 0
        obs, r_plain, *_ = plain.step(aims)
        _, r_costly, *_ = costly.step(aims)
        np.testing.assert_allclose(r_plain - r_costly, 0.25 * ((aims == 1) & had), atol=1e-6)
    with pytest.raises(ValueError, match="aim_cost"):
        vec_spread_aim(make_sb3_vec_env(1, seed=0, **KW), aim_cost=-0.1)
