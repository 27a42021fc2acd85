"""Ray RLlib: the env creator's flattening and per-runner seeds, one PPO iteration of
agents/train_rllib.py on a local Ray instance, its checkpoint evaluated, two SAC iterations, the
set-encoder RLModule, and same-seed runs sampling the same episodes. The Ray tests skip without
the ``[ray]`` extra."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd.agents.rllib import env_creator, flatten_observation

ROOT = Path(__file__).resolve().parents[1]
HAS_RAY = importlib.util.find_spec("ray") is not None and importlib.util.find_spec("ray.rllib") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="ray[rllib] is not installed (pip install '.[ray]')")
KW = dict(reward={"recognition": 1.0, "correct": 1.0}, max_touches=8, n_max=8, observe_variance=False)


def test_creator_flattens_as_gymnasium_does_and_spreads_seeds_over_runners_and_slots():
    single = env_creator(dict(KW))
    dict_env = gym.make("fistd/TactileExplore-v0", **KW)
    space = dict_env.observation_space
    assert single.observation_space.shape == (gym.spaces.flatdim(space),)
    obs, _ = dict_env.reset(seed=21)
    flat, _ = single.reset(seed=21)
    np.testing.assert_array_equal(flat, gym.spaces.flatten(space, obs))
    np.testing.assert_array_equal(flatten_observation(obs), flat)
    np.testing.assert_array_equal(flatten_observation(obs, list(space.spaces)), flat)

    # RLlib resets env runner w's env with seed S + w; slot j then starts from (S + w) * n + j: the
    # same object, pose and first touch as one env reset with that seed.
    n = 3
    firsts = set()
    action = np.array([0.0, 1.0, 0.1, -0.1], np.float32)
    for runner_seed in (5, 6):
        venv = env_creator(dict(KW, num_envs=n, seed=5))
        assert venv.single_observation_space == single.observation_space
        _, info = venv.reset(seed=runner_seed)
        touched, *_ = venv.step(np.tile(action, (n, 1)))
        for j in range(n):
            _, ref_info = single.reset(seed=runner_seed * n + j)
            assert info["object_id"][j] == ref_info["object_id"]
            np.testing.assert_array_equal(info["object_pose"][j], ref_info["object_pose"])
            np.testing.assert_array_equal(touched[j], single.step(action)[0])
            firsts.add((ref_info["object_id"], tuple(ref_info["object_pose"])))
        venv.close()
    assert len(firsts) == 2 * n  # six slots, six different first episodes


def test_bad_rllib_input_is_reported(monkeypatch):
    from fistd.agents.evaluation import load_policy
    from fistd.agents.rllib import require_ray

    with monkeypatch.context() as m:
        m.setitem(sys.modules, "ray", None)  # as if ray were not installed
        with pytest.raises(ImportError, match=r"pip install '\.\[ray\]'"):
            require_ray()
        with pytest.raises(ImportError, match="Ray RLlib is not installed"):
            load_policy("rllib:/nowhere", 8, 0)

    with pytest.raises(ValueError, match="rllib:<checkpoint dir>"):
        load_policy("nonsense", 8, 0)
    out = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "train_rllib.py"), "--reward", "nope"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "invalid choice: 'nope'" in out.stderr and "recognition" in out.stderr
    if HAS_RAY:
        with pytest.raises(FileNotFoundError, match="not an RLlib algorithm checkpoint"):
            load_policy(f"rllib:{ROOT}", 8, 0)


@pytest.fixture(scope="module")
def ray_local():
    """A small local Ray instance for the module's tests (2 CPUs, 100 MB object store)."""
    if not HAS_RAY:
        pytest.skip("ray[rllib] is not installed (pip install '.[ray]')")
    import ray

    sys.path.insert(0, str(ROOT / "agents"))
    ray.init(num_cpus=2, object_store_memory=100 << 20, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
    sys.path.remove(str(ROOT / "agents"))


@needs_ray
def test_one_ppo_iteration_trains_saves_and_evaluates(ray_local, tmp_path, capsys):
    import train_rllib
    from fistd.agents.evaluation import evaluate, load_policy

    out = tmp_path / "ppo"
    args = ["--algo", "ppo", "--iterations", "1", "--num-env-runners", "1", "--envs-per-runner", "4"]
    args += ["--batch", "64", "--touches", "8", "--seed", "3", "--out", str(out)]
    assert train_rllib.main(args) == 0
    log = capsys.readouterr().out
    # 64 steps = 16 per slot = two whole 8-touch episodes in each of the 4 slots; all trained on.
    assert "iter 1/1: 64 env steps sampled (64 total)" in log, log
    assert "(8 episodes)" in log and "total_loss" in log, log
    assert (out / "fistd.json").is_file() and ray_local.is_initialized()

    policy = load_policy(f"rllib:{out}", touches=8, seed=0)
    env = gym.make("fistd/TactileExplore-v0", **policy.env_kwargs)
    obs, _ = env.reset(seed=0)
    for _ in range(8):
        a = policy.act(obs)
        assert a.shape == (4,) and a.dtype == np.float32 and env.action_space.contains(a)
        obs, *_ = env.step(a)
    r = evaluate(f"rllib:{out}", "recognition", touches=8, episodes=2, seed=1_000_000)
    assert r["policy"] == f"rllib:{out}" and r["episodes"] == 2 and r["mean"]["touches_used"] == 8.0
    # The command line gives the same JSON as for the SB3 agents, and the same episodes again (the
    # deterministic policy is deterministic); a path relative to the working directory works too.
    cli = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "rllib:ppo"]
        + ["--touches", "8", "--episodes", "2", "--seed", "1000000", "--json", "--no-progress"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert cli.returncode == 0, cli.stderr
    line = json.loads(cli.stdout.strip().splitlines()[-1])
    assert set(line) == {"policy", "reward", "touches", "episodes", "mean", "ci95"}
    assert line["mean"] == r["mean"]


@needs_ray
def test_sac_updates_on_the_env_and_its_checkpoint_acts_in_the_action_space(ray_local, tmp_path, capsys):
    import train_rllib
    from fistd.agents.evaluation import load_policy

    out = tmp_path / "sac"
    args = ["--algo", "sac", "--iterations", "2", "--num-env-runners", "1", "--envs-per-runner", "4"]
    args += ["--learning-starts", "64", "--touches", "8", "--out", str(out)]
    assert train_rllib.main(args) == 0
    log = capsys.readouterr().out.splitlines()
    lines = [x for x in log if x.startswith("iter ")]
    assert len(lines) == 2 and "total_loss" in lines[1], log  # replayed transitions were learnt from
    for deterministic in (True, False):
        policy = load_policy(f"rllib:{out}", touches=8, seed=0, deterministic=deterministic)
        env = gym.make("fistd/TactileExplore-v0", **policy.env_kwargs)
        obs, _ = env.reset(seed=1)
        a = policy.act(obs)
        # The squashed Gaussian's mode or sample lies inside the bounds, not clipped onto them.
        assert env.action_space.contains(a) and np.all(np.abs(a) < 1.0), a


@needs_ray
def test_set_encoder_module_ignores_contact_order_and_padding_and_trains(ray_local, tmp_path, capsys):
    import torch
    import train_rllib
    from fistd.agents.evaluation import load_policy
    from fistd.agents.rllib_set import TactileSetPPOModule, layout

    env = gym.make("fistd/TactileExplore-v0", **KW)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(8):
        obs, *_ = env.step(np.array([0.0, 1.0, *rng.uniform(-0.2, 0.2, 2)], np.float32))
    n = int(obs["mask"].sum())
    assert n >= 3
    lay = layout(env.observation_space)
    flat_space = gym.spaces.Box(-1, 1, (gym.spaces.flatdim(env.observation_space),), np.float32)
    torch.manual_seed(0)
    module = TactileSetPPOModule(
        observation_space=flat_space, action_space=env.action_space, model_config={"layout": lay}
    )

    def feats(o):
        return module.features(torch.from_numpy(flatten_observation(o))[None])

    f = feats(obs)
    perm = rng.permutation(n)
    shuffled = {k: v.copy() for k, v in obs.items()}
    padded = {k: v.copy() for k, v in obs.items()}
    for k in ("points", "normals"):
        shuffled[k][:n] = obs[k][perm]
        padded[k][n:] = 0.7  # garbage in the masked rows
    torch.testing.assert_close(feats(shuffled), f, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(feats(padded), f)
    moved = {k: v.copy() for k, v in obs.items()}
    moved["points"][0] += 0.1  # a real contact elsewhere changes the features
    assert not torch.allclose(feats(moved), f)

    out = tmp_path / "set"
    args = ["--encoder", "set", "--iterations", "1", "--num-env-runners", "1", "--envs-per-runner", "4"]
    assert train_rllib.main([*args, "--batch", "64", "--touches", "8", "--out", str(out)]) == 0
    assert "total_loss" in capsys.readouterr().out
    policy = load_policy(f"rllib:{out}", touches=8, seed=0)
    assert env.action_space.contains(policy.act(obs))
    with pytest.raises(SystemExit):
        train_rllib.main(["--algo", "sac", "--encoder", "set"])
    with pytest.raises(SystemExit):
        train_rllib.main(["--entropy-coeff", "-0.1"])
    assert "--entropy-coeff must be a finite number >= 0" in capsys.readouterr().err


def _first_episodes(seed: int, num_env_runners: int = 2):
    """The first 16 steps of every slot of every env runner of a fresh PPO algorithm."""
    import train_rllib
    from train_ppo import env_kwargs

    kw = env_kwargs("recognition", 8, None, False)
    algo = train_rllib.build_config("ppo", kw, seed, num_env_runners, 2, batch=64).build_algo()
    try:
        per_runner = algo.env_runner_group.foreach_env_runner(
            lambda r: r.sample(num_timesteps=16, explore=True), local_env_runner=False
        )
    finally:
        algo.stop()
    return [
        [
            (
                e.get_infos()[0]["object_id"],
                e.get_infos()[0]["object_pose"],
                e.get_observations(),
                e.get_actions(),
            )
            for e in episodes
        ]
        for episodes in per_runner
    ]


@needs_ray
def test_same_seed_samples_the_same_episodes_and_runners_differ(ray_local):
    a, b = _first_episodes(7), _first_episodes(7)
    assert len(a) == 2 and all(len(r) >= 2 for r in a)  # 2 runners x 2 slots, whole episodes
    for ra, rb in zip(a, b, strict=True):
        assert len(ra) == len(rb)
        for (ida, pa, oa, aa), (idb, pb, ob, ab) in zip(ra, rb, strict=True):
            assert ida == idb
            np.testing.assert_array_equal(pa, pb)
            np.testing.assert_array_equal(oa, ob)
            np.testing.assert_array_equal(aa, ab)
    # The two runners' two slots start from four different seeds: four objects or poses.
    starts = {(i, tuple(p)) for r in a for (i, p, _, _) in r[:2]}
    assert len(starts) == 4
