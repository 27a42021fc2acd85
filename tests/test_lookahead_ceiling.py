"""``agents/lookahead_ceiling.py``: the planner given the truth as its belief, a diagnostic."""

import json
import subprocess
import sys
from pathlib import Path

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from agent_scripts import agent_script
from fistd.agents.evaluation import step_policy
from fistd.disambiguate import _support
from fistd.recognition.recognizer import SUPPORT_SET
from scipy.spatial import cKDTree
from test_disambiguate import world_to_model as reference_world_to_model

ROOT = Path(__file__).resolve().parents[1]


def _ceiling():
    return agent_script("lookahead_ceiling")


def _chosen_belief(pol, object_id="042_adjustable_wrench", seed=8000010):
    """Plays ``pol`` past its spread pokes; returns its belief at the first chosen state, the
    env's info and the env."""
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=16
    )
    pol.bind(env)
    env = pol.wrap(env)
    obs, info = env.reset(seed=seed, options={"object_id": object_id})
    pol.reset()
    while pol.belief is None:
        obs, *_ = step_policy(env, pol, obs)
    return pol.belief, info, env


def test_the_true_pose_belief_puts_the_cloud_on_the_true_model():
    lc = _ceiling()
    pol = lc.TruthBelief("pose", touches=16, n_sides=32)
    (hyp, pts, _), info, env = _chosen_belief(pol)
    assert hyp.object_ids == ["042_adjustable_wrench"] and list(hyp.weights) == [1.0]
    np.testing.assert_allclose(hyp.transforms[0], reference_world_to_model(info["object_pose"]), atol=1e-12)
    # The frame is the registration's: the sensed contacts land on the model's surface points.
    rec, _ = _support(pol.weights, pol.probe_radius)
    i = hyp.indices[0]
    m = hyp.transforms[0]
    d, _ = cKDTree(rec._support().points(i)).query(pts @ m[:3, :3].T + m[:3, 3])
    assert np.sqrt(np.mean(d**2)) < 2e-3  # the model points are a few mm apart
    env.close()


def test_an_offset_pose_is_off_by_the_stated_angle_and_distance():
    lc = _ceiling()
    pol = lc.TruthBelief("pose", off_mm=3.0, seed=2, touches=16, n_sides=32)
    (hyp, _, _), info, env = _chosen_belief(pol)
    off = hyp.transforms[0] @ np.linalg.inv(reference_world_to_model(info["object_pose"]))
    angle = np.degrees(np.arccos(np.clip((np.trace(off[:3, :3]) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(3.0, abs=1e-6)
    assert np.linalg.norm(off[:3, 3]) == pytest.approx(3e-3, abs=1e-9)
    env.close()


def test_the_true_class_belief_is_its_registration_on_the_cloud():
    lc = _ceiling()
    pol = lc.TruthBelief("class", touches=16, n_sides=32)
    (hyp, pts, _), info, env = _chosen_belief(pol)
    rec, _ = _support(pol.weights, pol.probe_radius)
    cls = list(rec.classes).index(info["object_id"])
    assert hyp.indices == [cls]
    np.testing.assert_array_equal(hyp.transforms[0], rec._support().register(pts, [cls])[0][0])
    with pytest.raises(ValueError, match="'class' or 'pose'"):
        lc.TruthBelief("object")
    env.close()


def test_the_script_runs_the_rows_and_pairs_them(tmp_path):
    out = tmp_path / "ceiling"
    cmd = [sys.executable, str(ROOT / "agents" / "lookahead_ceiling.py"), "--episodes", "2", "--sides", "32"]
    cmd += ["--only", "true-pose", "--out", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(out.with_suffix(".json").read_text())
    assert list(got["results"]) == ["spread32", "planner", "true-pose"]
    for name, res in got["results"].items():
        assert res["episodes"] == 2 and [r["seed"] for r in res["per_episode"]] == [8000000, 8000001]
        assert res["touches"] == (32 if name == "spread32" else 16)
    assert "| true-pose |" in run.stdout


def test_pose_cover_measures_the_registered_poses_against_the_truth():
    # One state: the closest of the refined poses is at most as far as the lowest-loss one and as
    # the one the evidence picks; with the truth as the only pose the distance would be 0, and a
    # registration of 10 contacts is not that exact.
    # The local search starts from each pose and keeps a nudge only if the evidence rises.
    d = _ceiling().pose_cover(1, refine=4, touches=10, sides=32, rounds=2, samples=8)
    assert d.shape == (1, 5) and np.isfinite(d).all()
    assert d[0, 1] <= d[0, 0] and d[0, 1] <= d[0, 2]
    assert d[0, 1] > 0.01  # mm
