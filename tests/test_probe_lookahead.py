"""``agents/probe_lookahead.py``: what a network can predict of the lookahead planner's choices."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from agent_scripts import agent_script

pytest.importorskip("torch")
ROOT = Path(__file__).resolve().parents[1]


def _probe():
    return agent_script("probe_lookahead")


def _synthetic(states: int = 4000, sides: int = 12, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    scores = rng.normal(0.5, 0.05, (states, sides))
    used = rng.random((states, sides)) < 0.3
    used[:, 0] = False  # every state keeps a side
    scores[used] = -np.inf
    return {"scores": scores, "episode": np.arange(states) // 4}


def test_the_fit_recovers_the_teachers_choice_from_its_score_and_nothing_from_noise():
    """With the teacher's score among a side's features the fitted pick is nearly the teacher's
    (its regret a small share of a random side's); with noise alone it is a random side's."""
    probe = _probe()
    d = _synthetic()
    rng = np.random.default_rng(1)
    noise = rng.normal(size=d["scores"].shape + (3,)).astype(np.float32)
    informed = noise.copy()
    informed[..., 0] = np.where(np.isfinite(d["scores"]), (d["scores"] - 0.5) / 0.05, 0.0)
    good, _ = probe.fit_and_score(informed, d, tau=0.01, epochs=15, hidden=32, seed=0)
    blind, _ = probe.fit_and_score(noise, d, tau=0.01, epochs=15, hidden=32, seed=0)
    assert good["recovered"] > 0.8 and good["val_agreement"] > 0.5
    assert abs(blind["recovered"]) < 0.25 and blind["val_agreement"] < 2 * blind["val_agreement_random"]
    for r in (good, blind):  # a cross-entropy is never below the targets' entropy
        assert r["val_cross_entropy"] >= r["val_target_entropy"] - 1e-4
        assert r["val_uniform"] == pytest.approx(
            np.log(np.isfinite(d["scores"][d["episode"] % 10 == 9]).sum(1)).mean()
        )


def test_the_recovered_share_is_reported_per_true_object():
    """States of one object whose features carry the teacher's score, and of another whose
    features are noise: the per-object shares tell them apart (high for the first, near 0 for the
    second), on the fitted and on the held-out states."""
    probe = _probe()
    d = _synthetic()
    d["truth"] = (d["episode"] // 10 % 2) * 5  # support-set objects 0 and 5, alternate blocks of ten
    rng = np.random.default_rng(2)
    x = rng.normal(size=d["scores"].shape + (3,)).astype(np.float32)
    told = (d["truth"] == 0)[:, None] & np.isfinite(d["scores"])
    x[..., 0] = np.where(told, (d["scores"] - 0.5) / 0.05, x[..., 0])
    x[..., 1] = (d["truth"] == 0)[:, None]  # which kind of state it is
    row, _ = probe.fit_and_score(x, d, tau=0.01, epochs=15, hidden=32, seed=0)
    from fistd.recognition import SUPPORT_SET

    for key in ("fit_recovered_per_object", "val_recovered_per_object"):
        shares = row[key]
        assert set(shares) == {SUPPORT_SET[0], SUPPORT_SET[5]}
        assert shares[SUPPORT_SET[0]] > 0.7 and abs(shares[SUPPORT_SET[5]]) < 0.3, (key, shares)


def test_the_script_keeps_the_planners_states_and_their_model_frame_contacts_lie_on_the_model(tmp_path):
    """A short run: every kept state is one the teacher chose from (after its 8 spread pokes), and
    the heaviest hypothesis' predicted contacts, mapped by its registration into the model's frame
    (as the model-frame features map them), lie on that CAD model's surface (trimesh)."""
    trimesh = pytest.importorskip("trimesh")
    from fistd import objects
    from fistd.recognition import SUPPORT_SET

    stem = tmp_path / "probe"
    cmd = [sys.executable, str(ROOT / "agents" / "probe_lookahead.py"), "--episodes", "3", "--touches", "10"]
    out = subprocess.run(
        [*cmd, "--workers", "1", "--epochs", "1", "--hidden", "8", "--rollout", "1", "--out", str(stem)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(stem.with_suffix(".json").read_text())
    assert report["episodes"] == 3 and report["states"] == 3 * 2  # 10 touches, 8 spread first
    assert set(report["fits"]) == {"observation", "hypotheses", "model-frame", "all", "answer"}
    assert report["lattice_farthest_top1"] in (0.0, 1.0) and report["lattice_random_top1"] in (0.0, 1.0)
    for fit in report["fits"].values():  # each fitted student acted on a held-out episode
        assert fit["rollout_episodes"] == 1 and fit["rollout_top1"] in (0.0, 1.0)
    d = dict(np.load(stem.with_suffix(".npz")))
    assert (d["used"].sum(axis=1) >= 8).all() and np.isinf(d["scores"][d["used"] > 0.5]).all()
    for i in range(len(d["scores"])):
        mesh = objects.load(SUPPORT_SET[int(d["classes"][i, 0])])
        hit = d["hit"][i, 0] > 0
        a, t = d["transforms"][i, 0, :3, :3], d["transforms"][i, 0, :3, 3]
        local = (d["points"][i, 0][hit] * d["workspace_radius"][i]) @ a.T + t
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(mesh.vertices, mesh.faces), local)
        assert hit.any() and dist.max() < 1e-6
    # the free-line student's features of candidate directions are the lattice's: scored as
    # candidates after the poked sides, the unused sides get the rows the fit saw
    from fistd.policies import fibonacci_directions

    probe = _probe()
    lattice, stats = probe.features(d, "all")
    dirs = fibonacci_directions(d["used"].shape[1])
    for i in range(len(d["scores"])):
        free = d["used"][i] < 0.5
        one = {k: v[i : i + 1] for k, v in d.items()}
        for k in ("hit", "travel", "points", "normals"):
            one[k] = one[k][:, :, free]
        one["used"] = np.zeros((1, int(free.sum())))
        one["dirs"], one["poked"] = dirs[free][None], dirs[~free][None]
        cand, _ = probe.features(one, "all", stats)
        np.testing.assert_allclose(cand[0], lattice[i, free], atol=1e-5)
    bad = subprocess.run([*cmd, "--tau", "0"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--tau > 0" in bad.stderr


def test_the_teachers_gap_per_object_is_its_best_side_above_a_random_unused_one():
    """The gap a choice can close, by true object: best free score minus the free scores' mean,
    averaged over the object's states (used sides, -inf, left out)."""
    from fistd.recognition import SUPPORT_SET

    inf = np.inf
    scores = np.array([[1.0, 0.0, -inf, -inf], [2.0, 2.0, 2.0, -inf], [0.0, 0.4, 0.2, -inf]])
    gap = _probe().teacher_gap_per_object(scores, np.array([0, 0, 3]))
    assert gap == pytest.approx({SUPPORT_SET[0]: (0.5 + 0.0) / 2, SUPPORT_SET[3]: 0.2})


def test_the_teacher_can_be_run_on_chosen_objects_only_and_an_unknown_one_is_refused(tmp_path):
    """``--objects``: every kept state is of the objects named, cycled by seed; a name outside
    the support set is refused with the valid ones listed, before any rollout."""
    from fistd.recognition import SUPPORT_SET

    stem = tmp_path / "probe"
    cmd = [sys.executable, str(ROOT / "agents" / "probe_lookahead.py"), "--episodes", "2", "--touches", "10"]
    cmd += ["--workers", "1", "--epochs", "1", "--hidden", "8", "--features", "observation"]
    out = subprocess.run(
        [*cmd, "--objects", "031_spoon", "025_mug", "--first-seed", "10000001", "--out", str(stem)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    d = dict(np.load(stem.with_suffix(".npz")))
    # seed 10,000,001 is on objects[1], 10,000,002 on objects[0]
    want = {10_000_001: SUPPORT_SET.index("025_mug"), 10_000_002: SUPPORT_SET.index("031_spoon")}
    assert set(d["episode"]) == set(want)
    assert all(d["truth"][i] == want[int(e)] for i, e in enumerate(d["episode"]))
    bad = subprocess.run([*cmd, "--objects", "031_spoon", "999_nothing"], capture_output=True, text=True)
    assert bad.returncode == 2 and "999_nothing" in bad.stderr and "025_mug" in bad.stderr


def test_the_line_teacher_is_lookahead_and_its_records_are_its_candidates_and_its_pokes():
    """``LineTeacher`` acts exactly as ``lookahead`` with the same seed (it only keeps records);
    each record's candidates are 192 evenly spread unit sides (a rotated Fibonacci lattice, so the
    same pairwise cosines), its pokes so far the ones it made, and the side it poked next is its
    best-scored candidate. A ``LineStudent`` whose network returns the teacher's own scores acts
    as the teacher."""
    import gymnasium as gym
    import torch
    from fistd.agents.planner_student import LineStudent, LineTeacher
    from fistd.lookahead import Lookahead
    from fistd.policies import fibonacci_directions
    from fistd.recognition.recognizer import SUPPORT_SET

    touches = 10
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=touches
    )
    teacher, plain = LineTeacher(touches, seed=3).bind(env), Lookahead(touches, seed=3).bind(env)
    records, actions = [], []
    obs, _ = env.reset(seed=5)
    teacher.reset()
    plain.reset()
    for _ in range(touches):
        a = teacher(obs)
        np.testing.assert_array_equal(a, plain(obs))
        if teacher.chosen is not None:
            records.append(teacher.chosen)
        actions.append(a)
        obs, *_ = env.step(a)
    assert len(records) == touches - 8 and teacher.log == plain.log
    lattice = fibonacci_directions(192)
    gram = np.sort((lattice @ lattice.T).ravel())
    for i, r in enumerate(records):
        np.testing.assert_allclose(np.linalg.norm(r["dirs"], axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(np.sort((r["dirs"] @ r["dirs"].T).ravel()), gram, atol=1e-5)
        done = ~np.isnan(r["poked"][:, 0])
        assert done.sum() == 8 + i and r["scores"].shape == (192,) and r["hit"].shape == (5, 192)
        if i + 1 < len(records):  # the next record's last poke is this one's best candidate
            best = r["dirs"][np.argmax(r["scores"])]
            np.testing.assert_allclose(records[i + 1]["poked"][8 + i], best, atol=1e-6)

    class TeachersScores(torch.nn.Module):  # a "network" that reads the planner's scores back
        def __init__(self):
            super().__init__()
            self.i = 0

        def forward(self, x):
            out = torch.as_tensor(records[self.i]["scores"], dtype=torch.float32)[None, :, None]
            self.i += 1
            return out

    student = LineStudent(TeachersScores(), "observation", None, touches, seed=3).bind(env)
    obs, _ = env.reset(seed=5)
    student.reset()
    for a in actions:
        np.testing.assert_allclose(student(obs), a, atol=1e-6)
        obs, *_ = env.step(a)
    env.close()


def test_a_line_student_is_fitted_with_dagger_saved_and_loaded_by_the_harness(tmp_path):
    """The script's line-teacher path end to end, tiny: lookahead's states, one DAgger round of
    the student's own states labelled by lookahead, the last student saved; the harness loads the
    ``.pt`` (by path and as ``trained:<name>``) into a student whose network is the saved one, and
    evaluates it."""
    import os

    import torch
    from fistd.agents.evaluation import load_policy

    stem, ckpt = tmp_path / "lines", tmp_path / "checkpoints"
    ckpt.mkdir()
    cmd = [
        sys.executable,
        str(ROOT / "agents" / "probe_lookahead.py"),
        "--teacher",
        "lines",
        "--touches",
        "10",
    ]
    cmd += [
        "--episodes",
        "2",
        "--workers",
        "1",
        "--epochs",
        "1",
        "--hidden",
        "8",
        "--features",
        "model-frame",
    ]
    cmd += ["--dagger", "1", "--dagger-episodes", "1", "--save", str(ckpt / "stu"), "--out", str(stem)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    data = np.load(stem.with_name("lines-dagger.npz"))
    assert len(np.unique(data["episode"])) == 3 and data["dirs"].shape[1:] == (192, 3)
    meta = json.loads((ckpt / "stu.json").read_text())
    assert meta["algo"] == "LineStudent" and meta["features"] == "model-frame" and meta["dagger_rounds"] == 1
    env = dict(os.environ, FISTD_CHECKPOINTS=str(ckpt))
    run = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "evaluate.py"), "--policy", "trained:stu", "--touches", "10"]
        + ["--episodes", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert json.loads(run.stdout.strip().splitlines()[-1])["mean"]["touches_used"] == 10
    pol = load_policy(str(ckpt / "stu.pt"), 10, 0)
    saved = torch.load(ckpt / "stu.pt", weights_only=True)
    for k, v in pol.act.net.state_dict().items():
        torch.testing.assert_close(v, saved["state_dict"][k])
    assert pol.act.which == "model-frame" and pol.act.touches == 10
    bad = subprocess.run(
        [*cmd[:-4], "--dagger", "1", "--features", "observation", "model-frame"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "one feature set" in bad.stderr


def test_a_saved_side_student_loads_as_one_and_acts_on_the_lattice_through_the_harness(tmp_path):
    """``save_student`` with ``n_sides`` writes a lattice student; the harness loads it with its
    network and statistics unchanged, wraps the env in side actions, and runs an episode whose
    pokes are distinct sides of the lattice."""
    import torch
    from fistd.agents.evaluation import evaluate, load_policy
    from fistd.agents.planner_student import SideStudent, mlp, save_student

    torch.manual_seed(0)
    net = mlp(46, 8)
    stats = (np.linspace(0, 1, 46), np.linspace(1, 2, 46))
    path = save_student(tmp_path / "side", net, "model-frame", stats, 10, {"note": "test"}, n_sides=32)
    pol = load_policy(str(path), 10, 0)
    assert isinstance(pol.act, SideStudent) and pol.act.teacher.n_sides == 32
    np.testing.assert_allclose(pol.act.stats[0], stats[0])
    np.testing.assert_allclose(pol.act.stats[1], stats[1])
    x = torch.randn(3, 46)
    torch.testing.assert_close(pol.act.net(x), net(x))
    ev = evaluate(pol, {"recognition": 1.0, "correct": 1.0}, 10, 1, 1_000_000)
    assert ev["mean"]["touches_used"] == 10 and pol.act.teacher.used.sum() == 10
    (tmp_path / "side.json").write_text(json.dumps({"algo": "PPO"}))
    with pytest.raises(ValueError, match="not a student checkpoint.*LineStudent or SideStudent"):
        load_policy(str(path), 10, 0)


def test_a_student_keeps_the_registration_its_teacher_used_and_can_be_given_another(tmp_path):
    """The sidecar records ``registration`` (absent: the paper's points); the loaded student's
    planner registers that way, ``load_student(registration=...)`` overrides it, and a shipped
    student, whose sidecar predates the option, loads with points."""
    from fistd.agents.planner_student import load_student, mlp, save_student

    stats = (np.zeros(46), np.ones(46))
    path = save_student(
        tmp_path / "o", mlp(46, 8), "model-frame", stats, 10, n_sides=32, registration="oriented"
    )
    assert json.loads(path.with_suffix(".json").read_text())["registration"] == "oriented"
    assert load_student(path).teacher.registration == "oriented"
    assert load_student(path, registration="points").teacher.registration == "points"
    plain = save_student(tmp_path / "p", mlp(46, 8), "model-frame", stats, 10, n_sides=32)
    assert "registration" not in json.loads(plain.with_suffix(".json").read_text())
    assert load_student(plain).teacher.registration == "points"
    line = save_student(tmp_path / "l", mlp(46, 8), "model-frame", stats, 10, registration="oriented")
    assert load_student(line).registration == "oriented"
    with pytest.raises(ValueError, match="points, oriented"):
        load_student(plain, registration="normals")


def test_a_students_registration_search_is_saved_merged_with_an_override_and_reaches_the_targets(tmp_path):
    """``registration_params`` rides in the sidecar, an override is merged over it (the harness's
    too, which names it in the policy), the shared support set is built with those settings, and
    an unknown name or a value the registration refuses is a ValueError saying what is valid."""
    from fistd.agents.evaluation import load_policy
    from fistd.agents.planner_student import load_student, mlp, save_student
    from fistd.disambiguate import Disambiguate
    from fistd.recognition import Recognizer
    from fistd.recognition.recognizer import registration_params_key

    stats = (np.zeros(46), np.ones(46))
    path = save_student(
        tmp_path / "t",
        mlp(46, 8),
        "model-frame",
        stats,
        10,
        n_sides=32,
        registration="oriented",
        registration_params={"translations": 6},
    )
    assert json.loads(path.with_suffix(".json").read_text())["registration_params"] == {"translations": 6}
    assert load_student(path).teacher.registration_params == (("translations", 6),)
    merged = load_student(path, registration_params={"restarts": 32}).teacher.registration_params
    assert merged == (("restarts", 32), ("translations", 6))
    pol = load_policy(str(path), 10, 0, registration_params={"translations": 2})
    assert pol.act.teacher.registration_params == (("translations", 2),)
    assert pol.name.endswith("registered with translations=2")
    # what the shared support set is built with: the Recognizer's targets carry the settings
    key = Disambiguate(10, registration_params={"translations": 6, "restarts": 16}).registration_params
    targets = Recognizer(**dict(key))._support()
    assert targets.params["translations"] == 6 and targets.params["restarts"] == 16
    assert Recognizer()._support().params["translations"] != 6  # not the default already
    with pytest.raises(ValueError, match="unknown registration_params translation;.*translations"):
        registration_params_key({"translation": 6})
    with pytest.raises(ValueError, match="translations.*at least 1"):
        Disambiguate(10, registration_params={"translations": 0})
    with pytest.raises(ValueError, match="registration_params"):
        registration_params_key({"restarts": -1})
    with pytest.raises(ValueError, match="applies to planner students"):
        load_policy("spread", 10, 0, registration_params={"translations": 6})


def test_an_ensemble_of_students_is_the_mean_of_their_logits_and_round_trips_through_the_harness(tmp_path):
    """``ensemble`` averages its members' logits (checked against each member's own output), a fit
    with ``n_members`` still recovers the teacher's choice from its score, and a saved ensemble
    loads through the harness with every member's weights and says how many it holds."""
    import torch
    from fistd.agents.evaluation import load_policy
    from fistd.agents.planner_student import ensemble, members, mlp, save_student

    torch.manual_seed(0)
    nets = [mlp(46, 8) for _ in range(3)]
    net = ensemble(nets)
    x = torch.randn(5, 46)
    torch.testing.assert_close(net(x), (nets[0](x) + nets[1](x) + nets[2](x)) / 3)
    assert ensemble(nets[:1]) is nets[0] and members(nets[0]) == [nets[0]]

    probe = _probe()
    d = _synthetic()
    informed = np.random.default_rng(1).normal(size=d["scores"].shape + (3,)).astype(np.float32)
    informed[..., 0] = np.where(np.isfinite(d["scores"]), (d["scores"] - 0.5) / 0.05, 0.0)
    fit, fitted = probe.fit_and_score(informed, d, tau=0.01, epochs=15, hidden=32, seed=0, n_members=2)
    assert len(members(fitted)) == 2 and fit["members"] == 2 and fit["recovered"] > 0.8

    stats = (np.zeros(46), np.ones(46))
    path = save_student(tmp_path / "three", net, "model-frame", stats, 10, n_sides=32)
    assert json.loads(path.with_suffix(".json").read_text())["members"] == 3
    loaded = load_policy(str(path), 10, 0).act.net
    assert len(members(loaded)) == 3
    torch.testing.assert_close(loaded(x), net(x))


def test_a_side_student_acts_on_another_lattice_when_asked_and_other_policies_refuse_one(tmp_path):
    """``sides`` puts a saved side student (and ``lookahead-sides``) on a lattice other than its
    sidecar's: the same network scores each of the new lattice's sides, its pokes are distinct
    sides of that lattice, and the name says so. A policy that has no lattice refuses ``sides``
    with an error naming what takes it, and so does a line student."""
    import torch
    from fistd.agents.evaluation import evaluate, load_policy
    from fistd.agents.planner_student import mlp, save_student

    torch.manual_seed(0)
    net = mlp(46, 8)
    stats = (np.zeros(46), np.ones(46))
    path = save_student(tmp_path / "side", net, "model-frame", stats, 10, n_sides=32)
    pol = load_policy(str(path), 10, 0, sides=64)
    assert pol.act.teacher.n_sides == 64 and pol.act.net is not None and pol.name.endswith("on 64 sides")
    ev = evaluate(pol, {"recognition": 1.0, "correct": 1.0}, 10, 1, 1_000_000)
    used = pol.act.teacher.used
    assert ev["mean"]["touches_used"] == 10 and used.shape == (64,) and used.sum() == 10
    assert load_policy(str(path), 10, 0).act.teacher.n_sides == 32  # the sidecar's, by default
    look = evaluate("lookahead-sides", "recognition", 4, 1, 1_000_000, sides=16)
    assert look["policy"] == "lookahead-sides on 16 sides"
    with pytest.raises(ValueError, match="lookahead-sides and to planner side students"):
        load_policy("spread", 10, 0, sides=64)
    line = save_student(tmp_path / "line", net, "model-frame", stats, 10)
    with pytest.raises(ValueError, match="n_sides applies to a side student"):
        load_policy(str(line), 10, 0, sides=64)
    with pytest.raises(ValueError, match=r"n_sides must be an integer in \[2, 4096\]"):
        load_policy(str(path), 10, 0, sides=1)


def test_a_side_student_defers_to_the_spread_side_on_its_spread_classes_and_the_sidecar_keeps_them(tmp_path):
    """With every support-set object among its ``spread_classes`` the student never uses its
    network: each poke is its teacher's spread side, so its sides are those of the lattice's
    farthest-side rule on the same observations, and every chosen state counts as deferred; with
    none (the default) it defers nowhere. The classes ride in the sidecar, an override replaces
    them, the harness reports the deferred states per episode, and an unknown object or a line
    student given classes is refused."""
    from fistd.agents.evaluation import evaluate, load_policy
    from fistd.agents.planner_student import load_student, mlp, save_student
    from fistd.recognition import SUPPORT_SET

    stats = (np.zeros(46), np.ones(46))
    path = save_student(
        tmp_path / "g", mlp(46, 8), "model-frame", stats, 10, n_sides=32, spread_classes=list(SUPPORT_SET)
    )
    assert json.loads(path.with_suffix(".json").read_text())["spread_classes"] == list(SUPPORT_SET)
    assert load_student(path).spread_classes == tuple(SUPPORT_SET)
    assert load_student(path, spread_classes=()).spread_classes == ()
    assert load_student(path, spread_classes="025_mug").spread_classes == ("025_mug",)
    reward = {"recognition": 1.0, "correct": 1.0}
    gated = load_policy(str(path), 10, 0)
    ev = evaluate(gated, reward, 10, 2, 1_000_000)
    chosen = [r["deferred"] for r in ev["per_episode"]]
    assert chosen == [2, 2]  # touches 9 and 10 come after the teacher's 8 spread pokes

    class Farthest:  # the lattice's farthest-side rule, acting on the same env and observations
        def __init__(self, student):
            self.t = student.teacher

        def __call__(self, obs):
            self.t.observe(obs)
            side = int(np.argmax(self.t.spread_scores()))
            self.t.took(side, "spread")
            return side

    plain = load_policy(str(path), 10, 0, spread_classes=())
    rule = load_policy(str(path), 10, 0, spread_classes=())
    rule.act = Farthest(rule.act)
    sides = {}
    for name, pol in (("gated", load_policy(str(path), 10, 0)), ("rule", rule), ("plain", plain)):
        ev = evaluate(pol, reward, 10, 2, 1_000_000)
        t = pol.act.t if name == "rule" else pol.act.teacher
        sides[name] = t.used.copy()
        if name == "plain":
            assert [r["deferred"] for r in ev["per_episode"]] == [0, 0]
    np.testing.assert_array_equal(sides["gated"], sides["rule"])
    assert plain.name.endswith("deferring on no class")
    with pytest.raises(ValueError, match="not support-set objects.*025_mug"):
        load_policy(str(path), 10, 0, spread_classes=["065_cups"])
    line = save_student(tmp_path / "l", mlp(46, 8), "model-frame", stats, 10)
    with pytest.raises(ValueError, match="applies to a side student"):
        load_student(line, spread_classes=["025_mug"])
    with pytest.raises(ValueError, match="applies to a side student"):
        save_student(tmp_path / "l2", mlp(46, 8), "model-frame", stats, 10, spread_classes=["025_mug"])
    with pytest.raises(ValueError, match="applies to planner side students"):
        load_policy("spread", 10, 0, spread_classes=["025_mug"])


def test_a_checkpoint_variant_runs_its_base_students_weights_with_its_own_settings(tmp_path, monkeypatch):
    """``trained:<variant>`` (a ``.json`` alone, ``variant_of`` a shipped student) loads the base's
    network and puts the variant's settings over the base's sidecar, so the two act alike but for
    those settings; the listing names it; a setting load_student does not read, or a missing base,
    is refused with what is valid."""
    from fistd.agents.evaluation import load_policy, shipped_checkpoints
    from fistd.agents.planner_student import mlp, save_student

    stats = (np.zeros(46), np.ones(46))
    save_student(tmp_path / "base", mlp(46, 8), "model-frame", stats, 10, n_sides=32)
    variant = {"variant_of": "base", "settings": {"spread_classes": ["025_mug"]}, "measured": "-"}
    (tmp_path / "base-deferred.json").write_text(json.dumps(variant))
    monkeypatch.setenv("FISTD_CHECKPOINTS", str(tmp_path))
    assert shipped_checkpoints() == ["base", "base-deferred"]
    base, deferred = load_policy("trained:base", 10, 0), load_policy("trained:base-deferred", 10, 0)
    assert base.act.spread_classes == () and deferred.act.spread_classes == ("025_mug",)
    assert deferred.name == "trained:base-deferred" and deferred.env_kwargs == {"max_touches": 10}
    for a, b in zip(base.act.net.state_dict().values(), deferred.act.net.state_dict().values(), strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    # the caller's argument still applies over the variant's settings
    assert load_policy("trained:base-deferred", 10, 0, spread_classes=()).act.spread_classes == ()
    (tmp_path / "bad.json").write_text(json.dumps({"variant_of": "base", "settings": {"width": 3}}))
    with pytest.raises(ValueError, match="sets \\['width'\\]; valid: touches, n_sides"):
        load_policy("trained:bad", 10, 0)
    (tmp_path / "orphan.json").write_text(json.dumps({"variant_of": "gone"}))
    with pytest.raises(FileNotFoundError, match="variant of 'gone'"):
        load_policy("trained:orphan", 10, 0)
