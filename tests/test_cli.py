"""The `fistd` command line."""

import re
import subprocess
import sys

import pytest
from fistd.cli import main


def test_demo_reports_contacts_and_coverage(capsys):
    assert main(["demo", "--quiet", "--pokes", "12", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    touched = int(re.search(r"(\d+) of 12 touches met", out).group(1))
    cover = float(re.search(r"coverage reached: ([\d.]+)%", out).group(1))
    assert 6 <= touched <= 12 and 2.0 < cover < 100.0


def test_demo_runs_any_scripted_policy(capsys):
    def contacts(*extra: str) -> int:
        assert main(["demo", "--quiet", "--pokes", "22", "--seed", "3", *extra]) == 0
        return int(re.search(r"; (\d+) contacts", capsys.readouterr().out).group(1))

    spread, press = contacts(), contacts("--policy", "press")
    assert spread <= 22 < press  # a poke senses one contact, a pressing rub several
    assert contacts("--policy", "strokes") >= 0  # the move primitive, set up by the demo


def test_demo_runs_a_shipped_trained_agent_as_the_harness_does(capsys):
    """``--policy trained:<name>``: the checkpoint's budget, observations and side wrapper; the
    same episode stepped here by hand gives the same contacts and the same classifier verdict."""
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym
    from fistd.agents.evaluation import load_trained

    assert main(["demo", "--quiet", "--policy", "trained:recognition-sides", "--object", "011_banana"]) == 0
    out = capsys.readouterr().out
    assert "16 touches of the trained:recognition-sides policy" in out  # its training budget
    pol = load_trained("trained:recognition-sides")
    kw = {k: v for k, v in pol.env_kwargs.items() if k not in ("reward", "objects")}
    env = pol.wrap(
        gym.make("fistd/TactileExplore-v0", object_id="011_banana", reward={"recognition": 0.0}, **kw)
    )
    obs, _ = env.reset(seed=0)
    pol.reset()
    for _ in range(16):
        obs, _, _, _, info = env.step(pol.act(obs))
    assert obs["sides_used"].sum() == 16  # masked: 16 distinct sides
    assert f"; {info['n_contacts']} contacts" in out
    assert f"the classifier's top guess: {info['top5'][0][0]} (p = {info['top5'][0][1]:.3f})" in out
    assert main(["demo", "--quiet", "--policy", "trained:recognition-sides", "--pokes", "4"]) == 0
    assert "4 touches of the trained" in capsys.readouterr().out


def test_demo_runs_a_planner_student_on_its_own_budget(capsys):
    """A shipped planner student runs its fitted budget (16) unless ``--pokes`` says otherwise,
    and its spread schedule is laid out for that budget: every poke is a distinct side."""
    pytest.importorskip("torch")
    from fistd.agents.evaluation import load_policy

    assert (
        main(["demo", "--quiet", "--policy", "trained:lookahead-student-sides", "--object", "025_mug"]) == 0
    )
    assert "16 touches of the trained:lookahead-student-sides policy" in capsys.readouterr().out
    pol = load_policy("trained:lookahead-student-sides", None, 0)
    assert pol.env_kwargs == {"max_touches": 16} and pol.act.teacher.touches == 16
    assert main(["demo", "--quiet", "--policy", "trained:lookahead-student-sides", "--pokes", "10"]) == 0
    assert "10 touches of the trained" in capsys.readouterr().out
    with pytest.raises(ValueError, match="needs a touch budget"):
        load_policy("spread", None, 0)


def test_demo_runs_a_move_mode_checkpoint_in_move_mode(tmp_path, capsys, monkeypatch):
    # the sidecar's action_mode decides the demo env's mode (a stroke agent's zip)
    pytest.importorskip("stable_baselines3")
    import json

    import gymnasium as gym
    from fistd.agents.extractor import TactileCloudExtractor
    from stable_baselines3 import PPO

    kw = dict(max_touches=5, n_max=32, observe_variance=False, action_mode="move")
    env = gym.make("fistd/TactileExplore-v0", object_id="025_mug", **kw)
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=32,
        batch_size=16,
        device="cpu",
        policy_kwargs=dict(features_extractor_class=TactileCloudExtractor),
    )
    model.save(tmp_path / "mover.zip")
    (tmp_path / "mover.json").write_text(json.dumps({"algo": "PPO", "env_kwargs": kw}))
    made = []
    real_make = gym.make
    monkeypatch.setattr(gym, "make", lambda *a, **k: made.append(k) or real_make(*a, **k))
    assert main(["demo", "--quiet", "--policy", str(tmp_path / "mover.zip")]) == 0
    assert made[-1]["action_mode"] == "move" and made[-1]["n_max"] == 32
    assert "5 touches of the" in capsys.readouterr().out


def test_demo_refuses_an_unknown_policy_or_checkpoint_naming_the_valid_ones(capsys):
    assert main(["demo", "--policy", "trained:nope"]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint at" in err and "shipped: " in err and "recognition-sides" in err
    with pytest.raises(SystemExit):
        main(["demo", "--policy", "sprad"])
    err = capsys.readouterr().err
    assert "unknown policy 'sprad'" in err and "press" in err and "trained:<name>" in err


def test_objects_lists_all_78_with_masses(capsys):
    assert main(["objects"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("78 YCB objects")
    assert re.search(r"025_mug\s+0\.1180\s+published", out)


def test_unknown_object_is_a_clear_error():
    r = subprocess.run(
        [sys.executable, "-m", "fistd.cli", "demo", "--object", "mugg"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "closest valid ids: 025_mug" in r.stderr


def run_cli(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "fistd.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_bad_numbers_name_their_option():
    r = run_cli("demo", "--pokes", "-5")
    assert (
        r.returncode == 2 and "--pokes must be at least 1, got -5" in r.stderr and "Traceback" not in r.stderr
    )
    r = run_cli("demo", "--seed", "-1")
    assert r.returncode == 2 and "--seed must be at least 0, got -1" in r.stderr
    r = run_cli("reconstruction", "--objects", "mug")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "025_mug" in r.stderr


def test_help_reads_cleanly():
    r = run_cli("--help")
    assert r.returncode == 0 and "recognition-curve" in r.stdout and "``" not in r.stdout
    r = run_cli("demo", "--help")
    assert "(default: 30;" in r.stdout and "--save" in r.stdout


def test_a_missing_extra_is_named(monkeypatch, capsys):
    import builtins

    real = builtins.__import__

    def no_torch(name, *a, **k):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError("No module named 'torch'", name="torch")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_torch)
    assert main(["train-classifier", "--epochs", "1"]) == 2
    assert "fistd train-classifier needs torch: pip install 'fistd[train]'" in capsys.readouterr().err


def test_demo_saves_a_picture(tmp_path):
    png = tmp_path / "demo.png"
    assert main(["demo", "--quiet", "--pokes", "6", "--save", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    from PIL import Image

    img = Image.open(png)
    assert img.size == (320, 240) and img.mode == "RGB"


def test_figures_write_pictures(tmp_path):
    pytest.importorskip("matplotlib")
    from fistd import cli

    out = tmp_path / "g.png"
    assert cli.main(["figures", "grasp", "--object", "005_tomato_soup_can", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["figures", "grasp", "--object", "nope", "--out", str(out)]) == 2


def test_the_policies_figure_tiles_every_pictured_policy(tmp_path):
    pytest.importorskip("matplotlib")
    from fistd import cli, figures
    from PIL import Image

    out = tmp_path / "p.png"
    assert cli.main(["figures", "policies", "--object", "025_mug", "--out", str(out)]) == 0
    rows = -(-len(figures.POLICIES) // 4)
    assert Image.open(out).size == (4 * 360, rows * (270 + figures.TITLE_HEIGHT))
