"""The side-choice action (fistd.agents.sides): each poke is one of N evenly spread sides."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd.agents.sides import SideChoice, side_actions, vec_side_choice
from fistd.policies import fibonacci_directions

KW = dict(object_id="025_mug", max_touches=6, observe_variance=False)


def test_a_side_is_the_poke_through_the_centre_from_that_lattice_direction():
    acts = side_actions(8)
    env = gym.make("fistd/TactileExplore-v0", **KW)
    base = env.unwrapped
    for a, d in zip(acts, fibonacci_directions(8), strict=True):
        # the env decodes the action back into the approach side it was made from
        az, el = a[0] * np.pi, a[1] * np.pi / 2
        np.testing.assert_allclose(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], d, atol=1e-6
        )
        np.testing.assert_array_equal(a[2:], 0.0)
    assert base.action_space.contains(acts[0])


def test_the_wrapper_is_the_bare_env_stepped_with_the_side_actions():
    wrapped = SideChoice(gym.make("fistd/TactileExplore-v0", **KW), n_sides=8)
    bare = gym.make("fistd/TactileExplore-v0", **KW)
    obs, _ = wrapped.reset(seed=5)
    ref, _ = bare.reset(seed=5)
    np.testing.assert_array_equal(obs["sides_used"], 0.0)
    acts = side_actions(8)
    for i in [3, 0, 3, 7, 1, 2]:
        obs, r, term, trunc, _ = wrapped.step(np.int64(i))
        ref, rr, rterm, rtrunc, _ = bare.step(acts[i])
        for k in ref:
            np.testing.assert_array_equal(obs[k], ref[k])
        assert (r, term, trunc) == (rr, rterm, rtrunc)
        assert obs["sides_used"][i] == 1.0 and wrapped.observation_space.contains(obs)
    assert obs["sides_used"].sum() == 5  # side 3 twice
    obs, _ = wrapped.reset(seed=6)
    np.testing.assert_array_equal(obs["sides_used"], 0.0)


def test_the_vec_form_matches_the_per_slot_streams():
    from fistd.agents.sb3 import make_sb3_vec_env

    venv = vec_side_choice(make_sb3_vec_env(2, seed=0, **KW), n_sides=8)
    assert venv.action_space == gym.spaces.Discrete(8)
    singles = [SideChoice(gym.make("fistd/TactileExplore-v0", **KW), n_sides=8) for _ in range(2)]
    obs = venv.reset()
    for i, s in enumerate(singles):  # make_sb3_vec_env seeds slot i with seed + i
        ref, _ = s.reset(seed=i)
        for k in ref:
            np.testing.assert_array_equal(obs[k][i], ref[k])
    rng = np.random.default_rng(0)
    for _ in range(KW["max_touches"]):
        acts = rng.integers(0, 8, 2)
        obs, rewards, dones, infos = venv.step(acts)
        for i, s in enumerate(singles):
            ref, r, term, trunc, _ = s.step(acts[i])
            assert rewards[i] == pytest.approx(r)
            got = infos[i]["terminal_observation"] if dones[i] else {k: v[i] for k, v in obs.items()}
            for k in ref:
                np.testing.assert_array_equal(got[k], ref[k])
    assert dones.all()
    np.testing.assert_array_equal(obs["sides_used"], 0.0)  # the next episodes start unused


def test_bad_side_actions_and_modes_are_refused_and_the_env_goes_on():
    env = SideChoice(gym.make("fistd/TactileExplore-v0", **KW), n_sides=8)
    env.reset(seed=0)
    for bad in (8, -1, 1.5, np.array([1, 2]), np.nan):
        with pytest.raises(ValueError, match="side"):
            env.step(bad)
    obs, *_ = env.step(2)
    assert obs["sides_used"].sum() == 1
    with pytest.raises(ValueError, match="n_sides"):
        SideChoice(gym.make("fistd/TactileExplore-v0", **KW), n_sides=1)
    with pytest.raises(ValueError, match="poke"):
        SideChoice(gym.make("fistd/TactileExplore-v0", action_mode="move", **KW))


def test_the_shipped_side_choice_agent_acts_through_its_wrapper():
    from fistd.agents.evaluation import evaluate, load_trained

    pol = load_trained("trained:recognition-sides")
    assert pol.env_kwargs["observe_probabilities"] and pol.wrap is not None
    env = pol.wrap(gym.make("fistd/TactileExplore-v0", **pol.env_kwargs))
    assert isinstance(env, SideChoice) and env.n_sides == 32
    obs, _ = env.reset(seed=1_000_000)
    a = pol.act(obs)
    assert env.action_space.contains(int(np.asarray(a).reshape(-1)[0]))
    for _ in range(16):  # MaskablePPO, acting through the masks: 16 touches, 16 distinct sides
        obs, *_ = env.step(pol.act(obs))
    assert obs["sides_used"].sum() == 16
    res = evaluate(pol, {"recognition": 1.0, "correct": 1.0}, 16, 2, 1_000_000)
    assert res["mean"]["contacts"] > 8  # distinct sides through the centre hit the object


def test_the_action_masks_are_the_sides_not_yet_poked_in_both_forms():
    from fistd.agents.sb3 import make_sb3_vec_env
    from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
    from stable_baselines3.common.vec_env import VecMonitor

    env = SideChoice(gym.make("fistd/TactileExplore-v0", **KW), n_sides=4)
    env.reset(seed=0)
    assert is_masking_supported(env) and get_action_masks(env).tolist() == [True] * 4
    for i, expected in [(2, [1, 1, 0, 1]), (0, [0, 1, 0, 1]), (1, [0, 0, 0, 1])]:
        env.step(i)
        assert get_action_masks(env).tolist() == [bool(e) for e in expected]
    env.step(3)  # every side poked, two touches left: every side is allowed again
    assert get_action_masks(env).all()

    venv = VecMonitor(vec_side_choice(make_sb3_vec_env(2, seed=0, **KW), n_sides=4))
    assert is_masking_supported(venv) and not venv.has_attr("no_such_attribute")
    venv.reset()
    venv.step(np.array([1, 3]))
    venv.step(np.array([2, 3]))  # slot 1 repeats a side
    np.testing.assert_array_equal(
        get_action_masks(venv), [[True, False, False, True], [True, True, True, False]]
    )
    assert venv.env_method("action_masks", indices=[1])[0].tolist() == [True, True, True, False]
    clouds = venv.env_method("tactile_cloud")  # the adapter's own per-slot methods still answer
    assert len(clouds) == 2 and all(len(c) > 0 for c in clouds)


def test_the_random_sides_baseline_pokes_distinct_lattice_sides_of_the_side_choice_space():
    from fistd.agents.evaluation import evaluate
    from fistd.policies import make_policy

    table = side_actions(32)
    p, again = make_policy("random-sides", 16, seed=4), make_policy("random-sides", 16, seed=4)
    picks = []
    for _ in range(16):
        a = p()
        np.testing.assert_array_equal(a, again())  # seeded
        (rows,) = np.flatnonzero((table == a).all(axis=1)).reshape(1, -1)
        picks.append(int(rows[0]))
    assert len(set(picks)) == 16  # distinct sides, as the masked action space allows
    p.reset()
    assert len({tuple(p()) for _ in range(32)}) == 32  # a fresh episode can use every side again
    res = evaluate("random-sides", "recognition", 6, 2, 1_000_000)
    assert res["policy"] == "random-sides" and res["mean"]["contacts"] > 3
