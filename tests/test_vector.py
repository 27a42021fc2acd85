"""The native vectorised env: the same episodes as N single envs, Gymnasium's autoreset modes,
errors that change nothing, the SB3 adapter, and fork safety (AsyncVectorEnv, SubprocVecEnv)."""

import os
import subprocess
import sys
import textwrap

import fistd
import gymnasium as gym
import numpy as np
import pytest
from fistd.policies import SpreadPokes

KW = dict(object_id="025_mug", max_touches=6, n_max=16)


def test_make_vec_returns_the_native_vector_env():
    v = gym.make_vec("fistd/TactileExplore-v0", num_envs=3, **KW)
    assert isinstance(v, fistd.TactileExploreVectorEnv)
    assert v.observation_space["variance"].shape == (3, 16, 16, 16)
    obs, _ = v.reset(seed=0)
    assert v.observation_space.contains(obs)


@pytest.mark.parametrize("mode,dim", [("poke", 4), ("move", 3)])
def test_slots_equal_single_envs_under_next_step_autoreset(mode, dim):
    """Slot i under seed s is TactileExploreEnv under seed s + i, across autoresets."""
    kw = dict(KW, action_mode=mode, objects=["025_mug", "011_banana", "037_scissors"], reward="variance")
    v = fistd.TactileExploreVectorEnv(3, **kw)
    singles = [gym.make("fistd/TactileExplore-v0", **kw) for _ in range(3)]
    obs, info = v.reset(seed=10)
    ref = [e.reset(seed=10 + i) for i, e in enumerate(singles)]
    for i, (o, inf) in enumerate(ref):
        assert info["object_id"][i] == inf["object_id"]
        for k in o:
            np.testing.assert_array_equal(obs[k][i], o[k])
    rng = np.random.default_rng(1)
    done = np.zeros(3, bool)
    for _ in range(20):
        a = rng.uniform(-1, 1, (3, dim)).astype(np.float32)
        obs, r, term, trunc, info = v.step(a)
        for i, e in enumerate(singles):
            if done[i]:
                o, inf = e.reset()
                ri, ti, tri = 0.0, False, False
            else:
                o, ri, ti, tri, inf = e.step(a[i])
            assert (r[i], term[i], trunc[i]) == (ri, ti, tri)
            assert info["object_id"][i] == inf["object_id"] and info["n_contacts"][i] == inf["n_contacts"]
            for k in o:
                np.testing.assert_array_equal(obs[k][i], o[k])
        done = term | trunc


def test_same_step_autoreset_reports_the_final_observation():
    v = fistd.TactileExploreVectorEnv(2, autoreset_mode="same_step", **KW)
    single = gym.make("fistd/TactileExplore-v0", **KW)
    v.reset(seed=3)
    o, _ = single.reset(seed=3)
    policy = SpreadPokes(6, seed=0)
    for _ in range(6):
        a = policy(None)
        obs, r, term, trunc, info = v.step(np.stack([a, a]))
        o, *_, inf = single.step(a)
    assert trunc.all() and "final_obs" in info and info["_final_obs"].all()
    for k in o:
        np.testing.assert_array_equal(info["final_obs"][0][k], o[k])
    assert info["final_info"]["n_contacts"][0] == inf["n_contacts"]
    assert np.all(obs["mask"] == 0) and np.all(info["touches"] == 0)  # the new episodes


def test_same_step_autoreset_with_slots_ending_apart_equals_single_envs():
    # Slot 1 starts over after two steps, so its episodes end two steps after the others': each
    # step returns the running slots' observations and the ended ones' new episodes, and
    # final_obs holds exactly the ended slots' last observations.
    v = fistd.TactileExploreVectorEnv(3, autoreset_mode="same_step", **KW)
    singles = [gym.make("fistd/TactileExplore-v0", **KW) for _ in range(3)]
    v.reset(seed=10)
    for i, e in enumerate(singles):
        e.reset(seed=10 + i)
    rng = np.random.default_rng(1)
    ended_apart = 0
    for t in range(14):
        if t == 2:
            v.reset(options={"reset_mask": np.array([False, True, False])})
            singles[1].reset()
        a = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        obs, r, term, trunc, info = v.step(a)
        done = term | trunc
        ended_apart += bool(done.any() and not done.all())
        for i, e in enumerate(singles):
            o, ri, ti, tri, inf = e.step(a[i])
            assert (r[i], term[i], trunc[i]) == (ri, ti, tri)
            if ti or tri:
                assert info["_final_obs"][i]
                for k in o:
                    np.testing.assert_array_equal(info["final_obs"][i][k], o[k])
                assert info["final_info"]["n_contacts"][i] == inf["n_contacts"]
                o, _ = e.reset()
            elif done.any():
                assert not info["_final_obs"][i]
            for k in o:
                np.testing.assert_array_equal(obs[k][i], o[k], err_msg=f"step {t}, slot {i}, {k}")
    assert ended_apart >= 2


def test_disabled_autoreset_needs_an_explicit_reset():
    v = fistd.TactileExploreVectorEnv(2, autoreset_mode="disabled", **KW)
    v.reset(seed=0)
    for _ in range(6):
        *_, trunc, _ = v.step(np.zeros((2, 4), np.float32))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="slot 0.*reset"):
        v.step(np.zeros((2, 4), np.float32))
    obs, info = v.reset(options={"reset_mask": np.array([True, False])})
    assert info["touches"].tolist() == [0, 6]
    with pytest.raises(RuntimeError, match="slot 1"):
        v.step(np.zeros((2, 4), np.float32))


def test_step_observations_are_the_slots_own_and_fresh_every_step():
    """The observations a step returns (written by each slot as it steps) are what the slots hold
    afterwards, and a later step never writes into arrays an earlier step returned."""
    v = fistd.TactileExploreVectorEnv(4, **dict(KW, observe_variance=True))
    v.reset(seed=3)
    rng = np.random.default_rng(2)
    kept = []
    for _ in range(9):  # past the 6-touch budget: autoresets included
        obs, *_ = v.step(rng.uniform(-1, 1, (4, 4)).astype(np.float32))
        held = v._core.observations()
        assert obs.keys() == held.keys()
        for k in obs:
            np.testing.assert_array_equal(obs[k], held[k])
        kept.append({k: (a, a.copy()) for k, a in obs.items()})
    for step in kept:
        for a, snapshot in step.values():
            np.testing.assert_array_equal(a, snapshot)
    assert not np.shares_memory(kept[0]["variance"][0], kept[1]["variance"][0])


def test_a_bad_action_in_one_slot_changes_nothing():
    v = fistd.TactileExploreVectorEnv(3, **KW)
    obs, _ = v.reset(seed=0)
    a = np.zeros((3, 4), np.float32)
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match="slot 2.*finite"):
        v.step(a)
    with pytest.raises(ValueError, match=r"shape \(3, 4\)"):
        v.step(np.zeros((2, 4)))
    after = v._core.observations()
    for k in obs:
        np.testing.assert_array_equal(after[k], obs[k])
    _, _, _, _, info = v.step(np.zeros((3, 4), np.float32))
    assert info["touches"].tolist() == [1, 1, 1]


def test_sb3_adapter_trains_ppo_and_reports_episodes():
    from fistd.agents.sb3 import make_sb3_vec_env
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(make_sb3_vec_env(4, seed=0, **KW, observe_variance=False))
    model = PPO("MultiInputPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert len(model.ep_info_buffer) > 0 and all(e["l"] == 6 for e in model.ep_info_buffer)
    venv.reset()
    _, _, dones, infos = venv.step(np.zeros((4, 4), np.float32))
    assert not dones.any() and infos[0]["touches"] == 1


FORK_SCRIPT = """
import multiprocessing as mp, numpy as np, gymnasium as gym, fistd
from fistd.policies import SpreadPokes
kw = dict(object_id="025_mug", max_touches=12, reward="grasp", observe_variance=False)
# The parent runs parallel code on the extension's thread pool before forking.
v = fistd.TactileExploreVectorEnv(2, **kw)
v.reset(seed=0)
for _ in range(12):
    v.step(np.stack([SpreadPokes(12, seed=i)(None) for i in range(2)]))
if "{kind}" == "gymnasium":
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("fistd/TactileExplore-v0", **kw)] * 2, context="fork")
    envs.reset(seed=1)
    for _ in range(12):
        obs, r, *_ = envs.step(np.stack([SpreadPokes(12, seed=i)(None) for i in range(2)]))
else:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv
    envs = make_vec_env("fistd/TactileExplore-v0", n_envs=2, env_kwargs=kw, vec_env_cls=SubprocVecEnv,
                        vec_env_kwargs=dict(start_method="fork"))
    envs.reset()
    for _ in range(12):
        obs, r, *_ = envs.step(np.stack([SpreadPokes(12, seed=i)(None) for i in range(2)]))
envs.close()
print("ok")
"""


@pytest.mark.parametrize("kind", ["gymnasium", "sb3"])
def test_forked_workers_do_not_hang(kind):
    """Before the per-process thread pool, the child's first parallel call waited forever."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(FORK_SCRIPT.format(kind=kind))],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


FORKED_BATCH_SCRIPT = """
import os, numpy as np, fistd
kw = dict(object_id="025_mug", max_touches=8, observe_variance=True)
actions = np.random.default_rng(0).uniform(-1, 1, (8, 2, 4)).astype(np.float32)
def run():
    v = fistd.TactileExploreVectorEnv(2, **kw)
    v.reset(seed=3)
    return [v.step(a)[1].tolist() for a in actions]
parent = run()  # starts the helper threads here
pid = os.fork()
if pid == 0:
    os._exit(0 if run() == parent else 3)
_, status = os.waitpid(pid, 0)
print(os.waitstatus_to_exitcode(status))
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_a_forked_child_steps_a_native_batch():
    """The batch's helper threads belong to the process that started them: a forked child starts
    its own (the inherited ones do not exist there) and steps the same episodes as the parent."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(FORKED_BATCH_SCRIPT)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0 and out.stdout.split()[-1] == "0", (out.stdout, out.stderr[-2000:])


NO_GLOBAL_POOL_SCRIPT = """
import os, numpy as np, gymnasium as gym, fistd
def threads():  # every thread but the extension's own pool ("fistd-<i>")
    return [t for t in os.listdir("/proc/self/task")
            if not open(f"/proc/self/task/{t}/comm").read().startswith("fistd-")]
env = gym.make("fistd/TactileExplore-v0", object_id="025_mug", max_touches=400, observe_variance=True)
env.reset(seed=0)
before = len(threads())
rng = np.random.default_rng(0)
for _ in range(400):
    *_, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    if term or trunc:
        break
n = len(env.unwrapped.tactile_cloud()["free"])
print(before, len(threads()), n)
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux's /proc")
def test_sequential_variance_steps_never_start_rayons_global_pool():
    """A default-grid variance step runs where it is called, without the thread pool: every
    parallel region it reaches must then stay sequential. One that called rayon directly would
    start rayon's global pool (new threads), which a forked child cannot use. Checked over a
    400-touch episode, whose thousands of points reach the GP's largest (parallel) code paths."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(NO_GLOBAL_POOL_SCRIPT)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    before, after, free = map(int, out.stdout.split())
    assert free > 2000, "the episode must grow the GP past its parallel thresholds"
    assert after == before, f"{after - before} threads started during the steps"


def test_sb3_info_list_matches_an_element_by_element_reading():
    """The adapter's list of info dicts (read with one ``tolist`` per key) holds the same values of
    the same Python types as reading every env's entry one numpy scalar at a time; a partly
    masked key reaches only the envs its mask names."""
    from fistd.agents.sb3 import _info_list

    venv = fistd.TactileExploreVectorEnv(3, **KW, observe_variance=False)
    venv.reset(seed=0)
    *_, info = venv.step(np.zeros((3, 4), np.float32))
    info = dict(
        info, grasp_success=np.array([True, False, True]), _grasp_success=np.array([True, False, False])
    )
    got = _info_list(info, 3)
    for i in range(3):
        want = {}
        for key, value in info.items():
            if key.startswith("_") or not info["_" + key][i]:
                continue
            v = value[i]
            want[key] = v.item() if isinstance(v, np.generic) else v
        assert got[i].keys() == want.keys()
        for key, v in want.items():
            assert type(got[i][key]) is type(v), (key, type(got[i][key]), type(v))
            np.testing.assert_array_equal(got[i][key], v)
    assert "grasp_success" in got[0] and "grasp_success" not in got[1] and "grasp_success" not in got[2]
    assert isinstance(got[0]["touches"], int) and isinstance(got[0]["object_id"], str)


def test_vector_infos_carry_the_single_envs_keys_and_values():
    kw = dict(KW, objects=["025_mug", "011_banana"], reward="recognition", table=True, observe_variance=False)
    v = fistd.TactileExploreVectorEnv(2, **kw)
    singles = [gym.make("fistd/TactileExplore-v0", **kw) for _ in range(2)]
    _, info = v.reset(seed=3)
    ref = [e.reset(seed=3 + i)[1] for i, e in enumerate(singles)]
    a = np.array([[0.1, 0.5, 0.0, 0.0], [-0.4, 0.3, 0.1, 0.0]], np.float32)
    for _ in range(2):
        _, _, _, _, info = v.step(a)
        ref = [e.step(a[i])[4] for i, e in enumerate(singles)]
    keys = set(ref[0]) - {"top5"}  # the ranked list is per slot: v.top5(i)
    assert keys == {k for k in info if not k.startswith("_")}
    assert {"in_top5", "table_height", "object_displacement"} <= keys
    for i, r in enumerate(ref):
        for k in keys:
            assert info["_" + k][i]
            np.testing.assert_array_equal(info[k][i], r[k], err_msg=k)
        assert v.top5(i) == r["top5"]


def test_max_episode_steps_truncates_each_slot_as_timelimit_does():
    kw = dict(KW, objects=["025_mug", "011_banana"], reward="coverage", observe_variance=False)
    native = gym.make_vec("fistd/TactileExplore-v0", num_envs=2, max_episode_steps=4, **kw)
    sync = gym.make_vec(
        "fistd/TactileExplore-v0", num_envs=2, vectorization_mode="sync", max_episode_steps=4, **kw
    )
    assert native.max_episode_steps == 4
    obs_n, _ = native.reset(seed=0)
    obs_s, _ = sync.reset(seed=0)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(11):
        a = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
        obs_n, r_n, term_n, trunc_n, _ = native.step(a)
        obs_s, r_s, term_s, trunc_s, _ = sync.step(a)
        np.testing.assert_array_equal(r_n, r_s)
        np.testing.assert_array_equal(term_n, term_s)
        np.testing.assert_array_equal(trunc_n, trunc_s)
        for k in obs_s:
            np.testing.assert_array_equal(obs_n[k], obs_s[k])
        ends += int(trunc_n.sum())
    assert ends == 4  # steps 4 and 9 (a next-step reset in between) in both slots, not 6 touches
    with pytest.raises(ValueError, match="max_episode_steps"):
        fistd.TactileExploreVectorEnv(2, max_episode_steps=0, **kw)


def test_reset_takes_one_object_id_per_slot_and_a_refused_one_changes_nothing():
    kw = dict(KW, objects=["025_mug", "011_banana", "037_scissors"], observe_variance=False)
    v = fistd.TactileExploreVectorEnv(3, **kw)
    _, info = v.reset(seed=0, options={"object_id": ["011_banana", None, "037_scissors"]})
    assert info["object_id"][0] == "011_banana" and info["object_id"][2] == "037_scissors"
    before = info["object_pose"].copy()
    with pytest.raises(ValueError, match="3 ids"):
        v.reset(options={"object_id": ["011_banana"]})
    with pytest.raises(KeyError, match="not a candidate"):
        v.reset(options={"object_id": ["011_banana", "no_such", None]})
    _, _, _, _, info = v.step(np.zeros((3, 4), np.float32))
    np.testing.assert_array_equal(info["object_pose"], before)
    v.close()
    with pytest.raises(RuntimeError, match="closed"):
        v.reset()


def test_sb3_adapter_applies_set_options_as_dummy_vec_env_does():
    from fistd.agents.sb3 import make_sb3_vec_env

    v = make_sb3_vec_env(4, seed=0, objects=["025_mug", "011_banana"], observe_variance=False)
    v.set_options({"object_id": "011_banana"})
    v.reset()
    assert v.venv._infos()["object_id"].tolist() == ["011_banana"] * 4
    v.set_options([{"object_id": "025_mug"}, {}, {"object_id": "025_mug"}, {"object_id": "011_banana"}])
    v.reset()
    ids = v.venv._infos()["object_id"].tolist()
    assert ids[0] == ids[2] == "025_mug" and ids[3] == "011_banana"
    v.set_options({"no_such_option": 1})
    with pytest.raises(ValueError, match="no_such_option"):
        v.reset()


def test_the_vector_env_renders_with_a_viewer_port_in_its_options():
    v = fistd.TactileExploreVectorEnv(
        2, render_mode="rgb_array", render_options={"width": 48, "height": 32, "port": 0}, **KW
    )
    v.reset(seed=0)
    frames = v.render()
    assert [f.shape for f in frames] == [(32, 48, 3)] * 2
    with pytest.raises(ValueError, match="valid: None, 'rgb_array'"):
        fistd.TactileExploreVectorEnv(2, render_mode="human", **KW)
