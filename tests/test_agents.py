"""What agents use: the set-encoder features extractor, the evaluation harness and its command
line, and checkpoints that the harness loads."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from agent_scripts import agent_script
from fistd.agents.evaluation import shipped_checkpoints

torch = pytest.importorskip("torch")
ROOT = Path(__file__).resolve().parents[1]


def observation_batch(variance: bool, seed: int = 0):
    env = gym.make("fistd/TactileExplore-v0", n_max=32, max_touches=10, observe_variance=variance)
    obs, _ = env.reset(seed=seed)
    for _ in range(10):
        obs, *_ = env.step(
            np.array([0.0, 1.0, *np.random.default_rng(seed).uniform(-0.2, 0.2, 2)], np.float32)
        )
    return env.observation_space, {k: torch.from_numpy(v[None]) for k, v in obs.items()}


@pytest.mark.parametrize("variance", [False, True])
def test_extractor_ignores_contact_order_and_padding(variance):
    from fistd.agents.extractor import TactileCloudExtractor

    space, obs = observation_batch(variance)
    torch.manual_seed(0)
    ext = TactileCloudExtractor(space)
    f = ext(obs)
    assert f.shape == (1, ext.features_dim) and torch.isfinite(f).all()
    n = int(obs["mask"].sum())
    assert n >= 3
    perm = torch.randperm(n)
    shuffled = {k: v.clone() for k, v in obs.items()}
    for k in ("points", "normals"):
        shuffled[k][0, :n] = obs[k][0, perm]
    padded = {k: v.clone() for k, v in obs.items()}
    padded["points"][0, n:] = 0.7  # garbage in masked rows
    padded["normals"][0, n:] = -0.3
    torch.testing.assert_close(ext(shuffled), f, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ext(padded), f)
    empty = {k: v.clone() for k, v in obs.items()}
    empty["mask"][:] = 0
    assert torch.isfinite(ext(empty)).all()


def test_extractor_reads_the_observed_probabilities():
    from fistd.agents.extractor import TactileCloudExtractor

    env = gym.make(
        "fistd/TactileExplore-v0",
        objects=["031_spoon"],
        n_max=16,
        max_touches=4,
        observe_variance=False,
        observe_probabilities=True,
    )
    from fistd.policies import SpreadPokes

    pol = SpreadPokes(4, seed=0)
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        obs, *_ = env.step(pol(obs))
    assert obs["probabilities"].max() > 0.1, "the pokes must have moved the belief"
    batch = {k: torch.from_numpy(v[None]) for k, v in obs.items()}
    torch.manual_seed(0)
    ext = TactileCloudExtractor(env.observation_space)
    without = {k: v for k, v in env.observation_space.spaces.items() if k != "probabilities"}
    assert ext.features_dim == TactileCloudExtractor(gym.spaces.Dict(without)).features_dim + 24
    f = ext(batch)
    np.testing.assert_array_equal(f[0, -24:].detach().numpy(), obs["probabilities"])  # concatenated as it is
    other = dict(batch, probabilities=torch.roll(batch["probabilities"], 1, dims=1))
    assert not torch.equal(ext(other), f)


def test_evaluation_uses_the_same_episodes_for_every_policy():
    from fistd.agents.evaluation import METRICS, evaluate

    a = evaluate("spread", "recognition", touches=8, episodes=6, seed=7)
    b = evaluate("random", "recognition", touches=8, episodes=6, seed=7)
    assert [e["object_id"] for e in a["per_episode"]] == [e["object_id"] for e in b["per_episode"]]
    assert set(a["mean"]) == set(METRICS) and a["mean"]["grasp_success"] is None
    for k in ("top1", "top5", "coverage"):
        assert 0.0 <= a["mean"][k] <= 1.0
    assert a["mean"]["touches_used"] == 8.0
    # The return is the reward's sum: final confidence − 1/24 for "recognition".
    r = a["per_episode"][0]
    assert r["return"] == pytest.approx(r["confidence"] - 1 / 24, abs=1e-6)


def test_the_per_object_breakdown_counts_each_objects_episodes_and_what_the_classifier_named():
    """``by_object`` over a real evaluation agrees with counting its rows by hand: each object's
    top-1 share, and the object named in its place (the row's ``named``, the env's top-1 id,
    which is the true object exactly when the episode is counted correct)."""
    from fistd.agents.evaluation import by_object, evaluate

    r = evaluate(
        "spread",
        "recognition",
        touches=3,
        episodes=8,
        seed=11,
        objects=["043_phillips_screwdriver", "044_flat_screwdriver"],
    )
    rows = r["per_episode"]
    assert all((e["named"] == e["object_id"]) == (e["top1"] == 1.0) for e in rows)
    table = by_object(r)
    assert list(table) == ["043_phillips_screwdriver", "044_flat_screwdriver"]
    for obj, got in table.items():
        mine = [e for e in rows if e["object_id"] == obj]
        assert got["episodes"] == len(mine) == 4
        assert got["top1"] == pytest.approx(sum(e["top1"] for e in mine) / 4)
        assert got["grasp_success"] is None and got["top1_posterior"] is None
        wrong = [e["named"] for e in mine if e["named"] != obj]
        if wrong:
            assert wrong.count(got["confused_with"]) == max(wrong.count(w) for w in wrong)
            assert got["confused_share"] == pytest.approx(wrong.count(got["confused_with"]) / 4)
        else:
            assert got["confused_with"] is None and got["confused_share"] is None
    fake = {
        "per_episode": [
            dict(rows[0], object_id="a", named="b", top1=0.0),
            dict(rows[0], object_id="a", named="a", top1=1.0),
        ]
    }
    assert by_object(fake)["a"]["confused_with"] == "b" and by_object(fake)["a"]["confused_share"] == 0.5
    assert by_object(fake)["a"]["top1"] == 0.5


def test_novel_objects_are_evaluated_without_the_classifiers_metrics():
    from fistd.agents.evaluation import evaluate

    r = evaluate("spread", "coverage", touches=4, episodes=2, objects=["002_master_chef_can", "025_mug"])
    assert [e["object_id"] for e in r["per_episode"]] == ["002_master_chef_can", "025_mug"]
    assert r["mean"]["top1"] is None and r["mean"]["confidence"] is None
    # the return is the coverage reward's sum, as on support-set objects
    assert r["mean"]["return"] == pytest.approx(r["mean"]["coverage"], abs=1e-6) and r["mean"]["coverage"] > 0
    with pytest.raises(ValueError, match="support-set objects"):
        evaluate("spread", "coverage", touches=4, episodes=1, objects=["002_master_chef_can"], posterior=True)


def test_evaluate_cli_prints_json_last(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "agents" / "evaluate.py"),
            "--policy",
            "rim",
            "--touches",
            "6",
            "--episodes",
            "3",
            "--json",
            "--no-progress",
            "--curve",
            "4",
            "6",
            "--out",
            str(tmp_path / "c"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["policy"] == "rim" and res["touches"] == 6 and res["episodes"] == 3
    assert res["mean"]["grasp_success"] is None and res["ci95"]["grasp_success"] is None
    assert (tmp_path / "c.csv").read_text().count("\n") == 3 and (tmp_path / "c.png").stat().st_size > 1000
    per = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "random", "--touches", "2"]
        + ["--episodes", "2", "--against", "spread", "--per-object", "--json", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert per.returncode == 0, per.stderr[-2000:]
    lines = per.stdout.strip().splitlines()
    res = json.loads(lines[-1])
    assert set(res["per_object"]) == {"025_mug", "037_scissors"}  # the support set's first two
    table = [ln.split("\t") for ln in lines if "\t" in ln]
    assert table[0][:3] == ["object", "episodes", "top1"] and "top1 difference" in table[0]
    assert sorted(row[0] for row in table[1:]) == sorted(res["per_object"])
    bad = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "nope"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "valid: spread" in bad.stderr
    refused = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "spread", "--touches", "2"]
        + ["--episodes", "1", "--registration-params", "translations=6", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "applies to planner students" in refused.stderr


def test_evaluate_reads_registration_settings_as_json_values_and_refuses_a_bare_name():
    ev = agent_script("evaluate")
    got = ev.parse_registration_params(["translations=6", "scale_range=[0.9, 1.1]", "oriented_grid=true"])
    assert got == {"translations": 6, "scale_range": [0.9, 1.1], "oriented_grid": True}
    with pytest.raises(ValueError, match="NAME=VALUE"):
        ev.parse_registration_params(["translations"])
    with pytest.raises(ValueError, match="not a number"):
        ev.parse_registration_params(["translations=six"])


def test_the_paired_difference_is_the_mean_of_per_episode_differences(tmp_path):
    from fistd.agents.evaluation import evaluate, paired_difference

    rim, spread = (evaluate(p, "recognition", 6, 6, 1_000_000) for p in ("rim", "spread"))
    d = paired_difference(rim, spread)
    conf = [np.array([e["confidence"] for e in r["per_episode"]]) for r in (rim, spread)]
    per = conf[0] - conf[1]
    assert d["against"] == "spread" and d["difference"]["grasp_success"] is None
    means = rim["mean"]["confidence"] - spread["mean"]["confidence"]
    assert d["difference"]["confidence"] == pytest.approx(means)
    assert d["ci95"]["confidence"] == pytest.approx(1.96 * per.std(ddof=1) / np.sqrt(6))
    same = paired_difference(spread, spread)
    assert same["difference"]["top1"] == 0.0 and same["ci95"]["top1"] == 0.0
    with pytest.raises(ValueError, match="same episodes"):
        paired_difference(rim, evaluate("spread", "recognition", 6, 6, 1_000_001))
    out = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "rim", "--against", "spread"]
        + ["--reward", "recognition", "--touches", "6", "--episodes", "6", "--json", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["paired"]["difference"]["confidence"] == pytest.approx(d["difference"]["confidence"])
    assert "paired, minus spread: top1" in out.stdout
    # Against another budget (the recognition goal's form): spread at 6 touches against spread at 3.
    out = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "spread", "--against", "spread"]
        + ["--against-touches", "3", "--reward", "recognition", "--touches", "6", "--episodes", "6"]
        + ["--json", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    three = evaluate("spread", "recognition", 3, 6, 1_000_000)
    six = evaluate("spread", "recognition", 6, 6, 1_000_000)
    want = six["mean"]["contacts"] - three["mean"]["contacts"]
    assert res["paired"]["against"] == "spread at 3 touches"
    assert res["paired"]["difference"]["contacts"] == pytest.approx(want) and want > 0


def test_a_trained_checkpoint_round_trips_through_the_harness(tmp_path):
    from fistd.agents.evaluation import evaluate, load_trained
    from fistd.agents.extractor import TactileCloudExtractor
    from fistd.agents.sb3 import make_sb3_vec_env
    from fistd.agents.training import TrainingRun
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    kw = dict(
        objects=["025_mug", "011_banana"], reward="coverage", max_touches=6, n_max=16, observe_variance=False
    )
    venv = VecMonitor(make_sb3_vec_env(4, seed=0, **kw))
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=16,
        batch_size=32,
        n_epochs=1,
        device="cpu",
        seed=0,
        policy_kwargs=dict(features_extractor_class=TactileCloudExtractor),
    )
    run = TrainingRun(model, tmp_path / "ckpt", kw, {"algo": "PPO", "task": "coverage"}, every=10**9)
    model.learn(128, callback=run.callback())
    run.save()
    meta = json.loads((tmp_path / "ckpt.json").read_text())
    assert meta["env_kwargs"]["n_max"] == 16 and meta["objects"] == kw["objects"]
    policy = load_trained(str(tmp_path / "ckpt.zip"))
    res = evaluate(policy, "coverage", 6, 4, 0, kw["objects"])
    # The policy's actions are the model's deterministic ones.
    env = gym.make("fistd/TactileExplore-v0", **kw)
    obs, _ = env.reset(seed=0, options={"object_id": "025_mug"})
    np.testing.assert_array_equal(policy.act(obs), model.predict(obs, deterministic=True)[0])
    assert 0.0 <= res["mean"]["coverage"] <= 1.0


SHIPPED = shipped_checkpoints(ROOT / "agents" / "checkpoints")


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_checkpoint_loads_and_touches_the_object(name):
    """SB3 agents (``.zip``) and planner students (``.pt``) alike."""
    from fistd.agents.evaluation import evaluate

    meta = json.loads((ROOT / "agents" / "checkpoints" / f"{name}.json").read_text())
    if "variant_of" in meta:  # a student's variant runs at its base's budget unless it sets one
        base = json.loads((ROOT / "agents" / "checkpoints" / f"{meta['variant_of']}.json").read_text())
        meta = base | meta.get("settings", {})
    touches = meta["env_kwargs"]["max_touches"] if "env_kwargs" in meta else meta["touches"]
    res = evaluate(f"trained:{name}", "coverage", touches, 2, 1_000_000, ["025_mug", "011_banana"])
    assert res["policy"] == f"trained:{name}" and res["mean"]["touches_used"] == touches
    # a trained agent touches what it cannot see (the failure this project started from: none)
    assert res["mean"]["contacts"] >= touches / 2


@pytest.mark.parametrize(
    "script",
    [
        "train_ppo.py",
        "train_sac.py",
        "train_ppo.py --residual --probabilities",
        "train_ppo.py --aim",
        "train_ppo.py --aim --aims centre,check --centre-prior 0.8",
        "train_ppo.py --sides 8 --maskable",
        "train_ppo.py --sides 8 --maskable --task recognition-posterior",
    ],
)
def test_training_scripts_run_end_to_end(tmp_path, script):
    """A tiny run of each script: it trains, evaluates on held-out seeds, writes the learning
    curve and a checkpoint that agents/evaluate.py then loads."""
    stem = tmp_path / "agent"
    args = [
        "--task",
        "coverage",
        "--object",
        "025_mug",
        "--touches",
        "6",
        "--n-envs",
        "2",
        "--out",
        str(stem),
        "--logdir",
        str(tmp_path / "tb"),
    ]
    script, *extra = script.split()
    args += extra
    if script == "train_ppo.py":
        args += ["--timesteps", "512", "--eval-every", "256"]
    else:
        args += ["--timesteps", "300", "--eval-every", "150"]
    env = dict(__import__("os").environ, FISTD_SAC_LEARNING_STARTS="64")

    def train(args):
        out = subprocess.run(
            [sys.executable, str(ROOT / "agents" / script), *args],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=ROOT / "agents",
            env=env,
        )
        assert out.returncode == 0, out.stderr[-3000:]

    train(args)
    assert stem.with_suffix(".zip").is_file() and stem.with_suffix(".curve.png").stat().st_size > 1000
    rows = stem.with_suffix(".curve.csv").read_text().splitlines()
    assert rows[0].startswith("env_steps,wall_seconds,train_return,eval_top1") and len(rows) >= 3
    ev = subprocess.run(
        [
            sys.executable,
            str(ROOT / "agents" / "evaluate.py"),
            "--policy",
            str(stem.with_suffix(".zip")),
            "--reward",
            "coverage",
            "--touches",
            "6",
            "--episodes",
            "2",
            "--objects",
            "025_mug",
            "--json",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr[-2000:]
    assert 0.0 <= json.loads(ev.stdout.splitlines()[-1])["mean"]["coverage"] <= 1.0
    if "--residual" in extra:  # the sidecar tells the harness to act through the wrapper
        assert json.loads(stem.with_suffix(".json").read_text())["residual"] == {"tilt": 0.35, "aim": 0.1}
    best = json.loads(stem.with_name("agent-best.json").read_text())["best"]  # the best evaluation's policy
    curve = list(csv.DictReader(stem.with_suffix(".curve.csv").open()))
    top = max(curve, key=lambda r: float(r["eval_return"]))  # the first of equal ones, as kept
    assert (best["eval_return"], best["env_steps"]) == (float(top["eval_return"]), int(top["env_steps"]))
    assert stem.with_name("agent-best.zip").is_file()
    if "--aim" in extra:  # the harness aims spread pokes through the same wrapper
        import gymnasium as gym
        from fistd.agents.aim import AIMS
        from fistd.agents.evaluation import load_trained

        aim_meta = json.loads(stem.with_suffix(".json").read_text())["aim"]
        if "--aims" in extra:  # the named aims, and the prior the policy started from
            assert aim_meta == {"aims": ["centre", "check"], "cost": 0.0, "centre_prior": 0.8}
        else:
            assert aim_meta == {"aims": ["centre", "contacts"], "cost": 0.0}
        pol = load_trained(str(stem.with_name("agent-best.zip")))
        aim_env = pol.wrap(gym.make("fistd/TactileExplore-v0", **pol.env_kwargs))
        assert aim_env.schedule.aims == tuple(AIMS.index(n) for n in aim_meta["aims"])
        obs, _ = aim_env.reset(seed=3)
        assert pol.act(obs) in (0, 1) and obs["plan"].shape == (3,)
    if extra == ["--aim"]:  # resuming takes this run's step size and entropy bonus, not the checkpoint's
        resume = ["--resume", str(stem.with_suffix(".zip")), "--ent-coef", "0.05", "--learning-rate", "1e-4"]
        train([*args[:-4], "--timesteps", "64", "--eval-every", "64", *resume])
        from stable_baselines3 import PPO

        resumed = PPO.load(str(stem.with_suffix(".zip")), device="cpu")
        assert (resumed.ent_coef, resumed.learning_rate) == (0.05, 1e-4)
    if "--sides" in extra:  # the harness acts through the same side-choice wrapper
        assert json.loads(stem.with_suffix(".json").read_text())["sides"] == {"n_sides": 8}
    if "--maskable" in extra:  # and masks the sides already poked: 6 touches, 6 distinct sides
        import gymnasium as gym
        from fistd.agents.evaluation import load_trained

        pol = load_trained(str(stem.with_name("agent-best.zip")))
        env = pol.wrap(gym.make("fistd/TactileExplore-v0", **pol.env_kwargs))
        obs, _ = env.reset(seed=3)
        for _ in range(6):
            obs, *_ = env.step(pol.act(obs))
        assert obs["sides_used"].sum() == 6
    if "recognition-posterior" in extra:  # the evaluations scored the posterior, added to the return
        assert json.loads(stem.with_suffix(".json").read_text())["posterior_weight"] == 1.0
        assert all(r["eval_top1_posterior"] not in ("", None) for r in curve)
        assert all(float(r["eval_return"]) >= float(r["eval_top1_posterior"]) - 1 / 24 - 1e-6 for r in curve)
    if "--probabilities" in extra:  # observed in training, so in the episodes the harness evaluates
        assert json.loads(stem.with_suffix(".json").read_text())["env_kwargs"]["observe_probabilities"]


def test_a_run_keeps_its_best_evaluation_and_a_resumed_run_only_replaces_it_with_a_better_one(
    tmp_path, monkeypatch
):
    """TrainingRun's ``-best`` files, with the evaluation replaced by a scripted score sequence."""
    import fistd.agents.training as training
    from fistd.agents.evaluation import METRICS

    class Model:  # what TrainingRun touches of an SB3 model
        num_timesteps = 0
        ep_info_buffer: list = []
        logger = type("Logger", (), {"record": lambda *a: None})()

        def save(self, path):
            Path(path).write_bytes(f"policy at {self.num_timesteps}".encode())

    scores = iter([0.2, 0.5, 0.3, 0.4, 0.6])
    monkeypatch.setattr(training, "load_trained", lambda path: None)

    def fake_evaluate(*args, posterior=False):
        assert not posterior  # no posterior_weight: the verdict is not scored
        mean = dict.fromkeys(METRICS, None) | {"return": next(scores), "top1": 0.5}
        return {"mean": mean, "policy": "p", "episodes": 1, "touches": 1}

    monkeypatch.setattr(training, "evaluate", fake_evaluate)
    monkeypatch.setattr(training, "summary_line", lambda r: "")
    kw = {"reward": "coverage", "max_touches": 1, "objects": ["025_mug"]}
    model, out = Model(), tmp_path / "run"
    run = training.TrainingRun(model, out, kw, {}, every=1)
    for step in (10, 20, 30):
        model.num_timesteps = step
        run.evaluate()
    best = json.loads((tmp_path / "run-best.json").read_text())["best"]
    assert (best["env_steps"], best["eval_return"]) == (20, 0.5)
    assert (tmp_path / "run-best.zip").read_bytes() == b"policy at 20"
    # resumed into the same stem: 0.4 does not replace the kept 0.5, 0.6 does
    again = training.TrainingRun(model, out, kw, {}, every=1, resumed_from=out.with_suffix(".zip"))
    for step in (40, 50):
        model.num_timesteps = step
        again.evaluate()
        kept = json.loads((tmp_path / "run-best.json").read_text())["best"]["env_steps"]
        assert kept == (20 if step == 40 else 50)


def test_a_posterior_run_picks_its_best_by_the_return_plus_the_weighted_verdict(tmp_path, monkeypatch):
    """With ``posterior_weight`` the evaluation scores the posterior and adds it to the return, as
    the training reward does; the pick then differs from the env's return alone."""
    import fistd.agents.training as training
    from fistd.agents.evaluation import METRICS

    class Model:
        num_timesteps = 0
        ep_info_buffer: list = []
        logger = type("Logger", (), {"record": lambda *a: None})()

        def save(self, path):
            Path(path).write_bytes(f"policy at {self.num_timesteps}".encode())

    # (env return, posterior verdict): by return alone step 10 is best; with 0.5 x verdict, step 20
    scores = iter([(0.9, 0.2), (0.7, 0.8), (0.6, 0.9)])
    monkeypatch.setattr(training, "load_trained", lambda path: None)

    def fake_evaluate(*args, posterior=False):
        assert posterior
        ret, verdict = next(scores)
        mean = dict.fromkeys(METRICS, None) | {"return": ret, "top1_posterior": verdict}
        return {"mean": mean, "policy": "p", "episodes": 1, "touches": 1}

    monkeypatch.setattr(training, "evaluate", fake_evaluate)
    monkeypatch.setattr(training, "summary_line", lambda r: "")
    kw = {"reward": {"recognition": 1.0}, "max_touches": 1, "objects": ["025_mug"]}
    model, out = Model(), tmp_path / "run"
    run = training.TrainingRun(model, out, kw, {}, every=1, posterior_weight=0.5)
    for step in (10, 20, 30):
        model.num_timesteps = step
        run.evaluate()
    best = json.loads((tmp_path / "run-best.json").read_text())
    assert best["best"]["env_steps"] == 20 and best["best"]["eval_return"] == pytest.approx(1.1)
    assert best["posterior_weight"] == 0.5
    assert [r["eval_return"] for r in run.rows] == pytest.approx([1.0, 1.1, 1.05])


def test_centre_prior_starts_the_aim_policy_at_the_stated_probabilities():
    """``train_ppo.py --centre-prior P``: a fresh PPO over the three aims puts P on the centre and
    (1 − P) / 2 on each other aim, on a real observation; the uniform default puts 1/3 on each."""
    import importlib.util

    from fistd.agents.aim import SpreadAim
    from stable_baselines3 import PPO

    spec = importlib.util.spec_from_file_location("train_ppo", ROOT / "agents" / "train_ppo.py")
    train_ppo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train_ppo)
    base = gym.make("fistd/TactileExplore-v0", max_touches=4, n_max=8, observe_variance=False)
    env = SpreadAim(base, n_aims=3)
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(0)

    def probs(model):
        t, _ = model.policy.obs_to_tensor(obs)
        return model.policy.get_distribution(t).distribution.probs.detach().numpy()[0]

    model = PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu")
    np.testing.assert_allclose(probs(model), [1 / 3] * 3, atol=0.02)
    train_ppo.centre_prior(model, 0.8)
    np.testing.assert_allclose(probs(model), [0.8, 0.1, 0.1], atol=0.02)


def test_oversampling_trains_some_slots_on_one_object_and_refuses_bad_specs(tmp_path):
    """``--oversample OBJ:K``: the run trains (K slots on OBJ alone) and says so in its sidecar;
    a spec outside the support set or with K not in (0, --n-envs) is refused naming what is valid."""
    base = [sys.executable, str(ROOT / "agents" / "train_ppo.py"), "--task", "coverage", "--touches", "4"]
    base += ["--n-envs", "2", "--logdir", str(tmp_path / "tb"), "--eval-episodes", "2"]
    stem = tmp_path / "over"
    run = ["--oversample", "024_bowl:1", "--timesteps", "128", "--eval-every", "128", "--out", str(stem)]
    ok = subprocess.run(
        [*base, *run],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert ok.returncode == 0, ok.stderr[-3000:]
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["oversample"] == {"object": "024_bowl", "env_slots": 1, "of": 2}
    assert len(meta["objects"]) == 24  # the evaluations stay on every object
    for bad in ("024_bowl:2", "024_bowl:0", "teapot:1", "024_bowl"):
        out = subprocess.run([*base, "--oversample", bad], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and "needs OBJ a support-set object" in out.stderr, bad


def test_imitating_the_gated_check_rule_gives_a_policy_that_follows_it(tmp_path):
    """``agents/imitate_rule.py``: the rule's choices are a function of the observation (budget
    and belief), the cloned policy's argmax follows them on the pokes it was fitted on, and the
    checkpoint loads in the harness with the two aims."""
    imitate_rule = agent_script("imitate_rule")
    probs = np.zeros((3, 24), np.float32)
    probs[[0, 1, 2], [3, 3, 5]] = 1.0
    obs = {"budget": np.array([[0.75], [0.5], [0.9]], np.float32), "probabilities": probs}
    np.testing.assert_array_equal(imitate_rule.rule_actions(obs, 32, 24, [3]), [1, 0, 0])
    stem = tmp_path / "bc"
    cmd = [sys.executable, str(ROOT / "agents" / "imitate_rule.py"), "--touches", "8", "--episodes", "2"]
    out = subprocess.run(
        [*cmd, "--after", "4", "--n-envs", "4", "--gate-slots", "2", "--epochs", "40", "--out", str(stem)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["aim"]["aims"] == ["centre", "check"] and meta["imitated"]["checks"] > 0
    assert min(meta["imitation_agreement"].values()) > 0.9
    from fistd.agents.evaluation import load_trained

    pol = load_trained(str(stem.with_suffix(".zip")))
    env = pol.wrap(gym.make("fistd/TactileExplore-v0", **(pol.env_kwargs | {"max_touches": 8})))
    assert env.action_space == gym.spaces.Discrete(2)


def test_lookahead_distillation_targets_are_the_teachers_scores_as_distributions():
    """``agents/imitate_lookahead.py``'s targets: a chosen state's softmax of the scores over the
    unused sides at the temperature (closed form), a spread state's best sides shared."""
    il = agent_script("imitate_lookahead")
    inf = np.inf
    scores = np.array([[0.5, 0.52, -inf, 0.49], [-0.2, -0.5, -0.2, -inf]])
    t = il.teacher_targets(scores, np.array(["chosen", "spread"]), tau=0.01)
    e = np.exp((np.array([0.5, 0.52, 0.49]) - 0.52) / 0.01)
    np.testing.assert_allclose(t[0], [e[0] / e.sum(), e[1] / e.sum(), 0.0, e[2] / e.sum()])
    np.testing.assert_allclose(t[1], [0.5, 0.0, 0.5, 0.0])


def test_distilling_the_lookahead_gives_a_side_choice_checkpoint_the_harness_loads(tmp_path):
    """Two DAgger rounds (the teacher's, then the student's episodes labelled by the teacher) in a
    spawned worker: every state is kept, the sidecar records both rounds (with the loss on the
    tenth of the episodes kept out of the fit), and the checkpoint acts in the side-choice env
    through the harness."""
    stem = tmp_path / "dagger"
    cmd = [sys.executable, str(ROOT / "agents" / "imitate_lookahead.py"), "--rounds", "2", "--episodes", "10"]
    out = subprocess.run(
        [
            *cmd,
            "--touches",
            "10",
            "--epochs",
            "2",
            "--eval-episodes",
            "1",
            "--workers",
            "1",
            "--out",
            str(stem),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    meta = json.loads(stem.with_suffix(".json").read_text())
    rounds = meta["imitated"]["rounds"]
    assert [r["acting"] for r in rounds] == ["teacher", "student"]
    assert [r["states"] for r in rounds] == [100, 200]  # 10 episodes of 10 touches per round
    for r in rounds:  # the held-out states' loss is bounded below by the targets' entropy
        assert r["val_cross_entropy"] >= r["val_target_entropy"] - 1e-6
        assert 0.0 <= r["val_agreement"] <= 1.0 and r["val_regret"] >= 0.0 and r["val_regret_uniform"] >= 0.0
    data = np.load(stem.with_suffix(".data.npz"))
    assert len(data["kinds"]) == 200 and sorted(set(data["episode"] // 100_000)) == [100, 101]
    assert meta["sides"] == {"n_sides": 32} and meta["algo"] == "MaskablePPO"
    from fistd.agents.evaluation import evaluate

    r = evaluate(str(stem.with_suffix(".zip")), touches=10, episodes=1, objects=("025_mug",))
    assert r["mean"]["touches_used"] == 10
    bad = subprocess.run([*cmd, "--tau", "0"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--tau > 0" in bad.stderr


def test_the_shipped_gate_agent_checks_late_on_the_bowl_and_not_on_the_mug():
    """``trained:grasp-gate32`` keeps the belief-gated check: on a bowl episode it checks, and only
    in the second half of the budget; on a mug episode it never checks."""
    from fistd.agents.evaluation import load_trained

    pol = load_trained("trained:grasp-gate32")
    for obj, expect in (("024_bowl", True), ("025_mug", False)):
        env = pol.wrap(gym.make("fistd/TactileExplore-v0", **(pol.env_kwargs | {"objects": [obj]})))
        obs, _ = env.reset(seed=1_000_003)
        pol.reset()
        checks = []
        for k in range(32):
            a = int(np.asarray(pol.act(obs)).reshape(-1)[0])
            if a == 1:
                checks.append(k)
            obs, *_ = env.step(a)
        assert bool(checks) == expect, (obj, checks)
        assert all(k >= 16 for k in checks), checks  # late: the rule it started from checks after 24


def test_resuming_an_aim_checkpoint_with_other_aims_is_refused():
    """The aims (and the latch) give the actions their meaning: resuming ``trained:grasp-gate32``
    (centre, check) as a centre/contacts run is refused, naming the flags it needs."""
    cmd = [sys.executable, str(ROOT / "agents" / "train_ppo.py"), "--task", "grasp", "--aim"]
    ckpt = str(ROOT / "agents" / "checkpoints" / "grasp-gate32.zip")
    cmd += ["--touches", "32", "--resume", ckpt, "--timesteps", "10"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr[-500:]
    assert "resume it with the same (--aims centre,check)" in out.stderr, out.stderr[-500:]


def test_shards_saved_by_evaluate_pool_and_pair_as_the_run_they_split(tmp_path):
    """Two runs of ``evaluate.py --save-episodes`` on halves of an episode range (shards at a
    multiple of the object cycle) pool in ``agents/pair_runs.py`` to the single run's per-episode
    rows, means and intervals (for a policy without its own random draws), and pair against the
    baselines they carry episode by episode; repeated episodes and mixed policies are refused."""
    from fistd.agents.evaluation import evaluate, paired_difference, pool_results

    objs = ["025_mug", "037_scissors"]
    base = [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "rim", "--against", "spread"]
    base += ["--against-touches", "3", "--reward", "recognition", "--touches", "6", "--objects", *objs]
    for seed in (1_000_000, 1_000_004):
        out = subprocess.run(
            base
            + ["--episodes", "4", "--seed", str(seed), "--no-progress"]
            + ["--save-episodes", str(tmp_path / f"rim-{seed}.json")],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr[-2000:]
    whole = evaluate("rim", "recognition", 6, 8, 1_000_000, objs)
    # spread pokes draw their order from a generator seeded with the run's first seed and drawn on
    # from episode to episode, so each shard's baseline is its own run's
    spread = pool_results([evaluate("spread", "recognition", 3, 4, s, objs) for s in (1_000_000, 1_000_004)])
    shards = [json.loads((tmp_path / f"rim-{s}.json").read_text()) for s in (1_000_004, 1_000_000)]
    pooled = pool_results(shards)
    assert pooled["per_episode"] == whole["per_episode"] and pooled["episodes"] == 8
    assert pooled["mean"] == pytest.approx(whole["mean"]) and pooled["ci95"] == pytest.approx(whole["ci95"])
    want = paired_difference(whole, spread)
    out = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "pair_runs.py")]
        + [str(tmp_path / f"rim-{s}.json") for s in (1_000_000, 1_000_004)]
        + ["--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["paired"]["against"] == "spread at 3 touches"
    assert got["paired"]["difference"] == pytest.approx(want["difference"])
    assert got["paired"]["ci95"]["confidence"] == pytest.approx(want["ci95"]["confidence"])
    with pytest.raises(ValueError, match="share episodes"):
        pool_results([shards[0], shards[0]])
    with pytest.raises(ValueError, match="different policy"):
        pool_results([shards[0], shards[0]["against"]])
    refused = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "pair_runs.py"), str(tmp_path / "rim-1000000.json")]
        + ["--against", str(tmp_path / "rim-1000004.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "same episodes" in refused.stderr


def test_a_saved_runs_episodes_run_again_alike_and_a_gated_student_differs_only_where_it_deferred(tmp_path):
    """``--episodes-of`` runs a saved run's episodes again (the same rows for the same policy); a
    side student deferring on some classes gives, in every episode where it did not defer, the
    very row of the same student without them, so ``--deferred-only`` episodes hold the whole
    difference; ``pair_runs.py --deferred-only`` pairs those."""
    import torch
    from fistd.agents.planner_student import mlp, save_student

    torch.manual_seed(0)
    stats = (np.zeros(46), np.ones(46))
    path = save_student(tmp_path / "s", mlp(46, 8), "model-frame", stats, 10, n_sides=32)
    objs = ["025_mug", "037_scissors", "011_banana", "024_bowl"]
    cmd = [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", str(path), "--touches", "10"]
    cmd += ["--reward", "recognition=1,correct=1", "--objects", *objs, "--no-progress"]

    def run(*extra):
        out = subprocess.run(cmd + list(extra), capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]

    run(
        "--episodes",
        "8",
        "--spread-classes",
        "025_mug",
        "011_banana",
        "--save-episodes",
        str(tmp_path / "g.json"),
    )
    run("--episodes", "8", "--save-episodes", str(tmp_path / "p.json"))
    run(
        "--episodes-of",
        str(tmp_path / "g.json"),
        "--deferred-only",
        "--save-episodes",
        str(tmp_path / "pd.json"),
    )
    gated, plain, again = (
        json.loads((tmp_path / f"{n}.json").read_text())["per_episode"] for n in ("g", "p", "pd")
    )
    deferred = [g["deferred"] > 0 for g in gated]
    assert any(deferred) and not all(deferred), deferred  # both kinds, or the test says nothing
    for g, p, d in zip(gated, plain, deferred, strict=True):
        if not d:
            assert {k: v for k, v in g.items() if k != "deferred"} == {
                k: v for k, v in p.items() if k != "deferred"
            }
    assert again == [p for p, d in zip(plain, deferred, strict=True) if d]
    out = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "pair_runs.py"), str(tmp_path / "g.json")]
        + ["--against", str(tmp_path / "pd.json"), "--deferred-only", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    want = np.mean(
        [g["confidence"] - p["confidence"] for g, p, d in zip(gated, plain, deferred, strict=True) if d]
    )
    assert got["result"]["episodes"] == sum(deferred)
    assert got["paired"]["difference"]["confidence"] == pytest.approx(want)
    # over all 8 episodes: the same sum of differences, the undeferred ones counting 0
    full = [g["confidence"] - p["confidence"] for g, p in zip(gated, plain, strict=True)]
    assert got["paired"]["over_all"]["difference"]["confidence"] == pytest.approx(np.mean(full))
    assert got["paired"]["over_all"]["ci95"]["confidence"] == pytest.approx(
        1.96 * np.std(full, ddof=1) / np.sqrt(8)
    )
    refused = subprocess.run(
        cmd + ["--episodes-of", str(tmp_path / "p.json"), "--deferred-only"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "none deferred" in refused.stderr
