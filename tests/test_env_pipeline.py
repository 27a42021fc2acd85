"""The env's FIST-D pipeline rewards: ``reward="grasp"`` (model-free grasp tried in physics) and
``reward="recognition"`` (Triangle-Net's confidence in the true object, per touch)."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd import grasp as fg
from fistd import objects
from fistd.policies import SpreadPokes
from fistd.recognition import Recognizer


def run_episode(env, pokes, seed=0):
    policy = SpreadPokes(pokes, seed=seed)
    obs, info = env.reset(seed=seed)
    steps = []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        steps.append((r, term, trunc, info))
        if term or trunc:
            return steps


@pytest.mark.parametrize("object_id", ["025_mug", "043_phillips_screwdriver"])
def test_grasp_reward_is_the_trial_of_the_planned_grasp(object_id):
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id=object_id,
        reward="grasp",
        grasp_source="raw",
        observe_variance=False,
        max_touches=24,
    ).unwrapped
    steps = run_episode(env, 24)
    assert all(r == 0.0 and "grasp_attempt" not in i for r, _, _, i in steps[:-1])
    reward, _, truncated, info = steps[-1]
    assert truncated
    a = info["grasp_attempt"]
    assert a["source"] == "raw" and a["cloud_points"] == info["n_contacts"]
    assert reward == float(a["success"])
    # the planner's top grasp, recomputed through the public API on the same cloud
    cloud = env.tactile_cloud()
    detected = fg.detect(cloud["points"], cloud["normals"])
    assert a["candidates"] == len(detected) > 0
    g = a["grasp"]
    np.testing.assert_allclose(g.pose, detected[0].pose, atol=1e-12)
    mesh, pose = objects.load(object_id), info["object_pose"]
    assert a["collides"] == fg.collides(mesh, pose, g)
    if a["collides"]:
        assert a["trial"] is None and not a["success"]
    else:
        t = fg.trial(mesh, pose, g)
        assert a["trial"].success == t.success == a["success"]
        assert a["trial"].displacement == pytest.approx(t.displacement, abs=1e-12)


def test_grasp_reward_plans_on_the_ugpis_surface_by_default():
    env = gym.make(
        "fistd/TactileExplore-v0", reward="grasp", observe_variance=False, max_touches=16
    ).unwrapped
    reward, _, _, info = run_episode(env, 16)[-1]
    a = info["grasp_attempt"]
    assert a["source"] == "ugpis" and a["cloud_points"] == 16384
    assert reward == float(a["success"])
    assert (a["trial"] is None) == (a["collides"] or a["grasp"] is None)


@pytest.mark.parametrize("sheet", ["void", "both"])
def test_ugpis_grasp_plans_on_the_void_facing_sheet(sheet):
    # The env's grasp equals Alg. 2 on fistd.UGPIS's cloud of that sheet, recomputed here.
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id="055_baseball",
        reward="grasp",
        observe_variance=False,
        max_touches=16,
        **({} if sheet == "void" else {"ugpis_sheet": sheet}),
    ).unwrapped
    info = run_episode(env, 16)[-1][3]
    a = info["grasp_attempt"]
    cloud = env.tactile_cloud()
    pts, nrm = fistd.UGPIS(cloud["points"], cloud["free"]).fit().sample_surface(16384, sheet=sheet)
    detected = fg.detect(pts, nrm)
    assert a["candidates"] == len(detected)
    # On a ball, 16 contacts leave a bubble around each: planned on both sheets no grasp passes
    # Alg. 2 (the bubbles' normals are half inward), on the void-facing sheet grasps do.
    if sheet == "void":
        assert len(detected) > 0
        np.testing.assert_allclose(a["grasp"].pose, detected[0].pose, atol=1e-9)
    else:
        assert a["grasp"] is None and a["failure"] == "no grasp passed the criteria"


def test_unknown_ugpis_sheet_names_the_valid_ones():
    with pytest.raises(ValueError, match='"both", "void"'):
        gym.make("fistd/TactileExplore-v0", reward="grasp", ugpis_sheet="outer")


def test_grasp_reward_with_too_few_contacts_fails_cleanly():
    # one poke from straight above: at most one contact, far below Alg. 2's minimum
    env = gym.make(
        "fistd/TactileExplore-v0",
        reward="grasp",
        grasp_source="raw",
        observe_variance=False,
        max_touches=1,
    ).unwrapped
    env.reset(seed=0)
    _, r, _, trunc, info = env.step(np.zeros(4, np.float32))
    assert trunc and r == 0.0
    a = info["grasp_attempt"]
    assert a["grasp"] is None and a["trial"] is None and "needs 10" in a["failure"]
    env.reset(seed=1)  # still usable
    assert "grasp_attempt" not in env._info()


def test_unknown_grasp_source_names_the_valid_ones():
    with pytest.raises(ValueError, match='"raw", "ugpis", "model"'):
        gym.make("fistd/TactileExplore-v0", reward="grasp", grasp_source="mesh")


def test_recognition_reward_telescopes_to_the_confidence_gained():
    env = gym.make(
        "fistd/TactileExplore-v0", reward="recognition", observe_variance=False, max_touches=32
    ).unwrapped
    steps = run_episode(env, 32)
    k = len(Recognizer.default().classes)
    total = sum(r for r, *_ in steps)
    info = steps[-1][3]
    assert total == pytest.approx(info["confidence"] - 1.0 / k, abs=1e-5)
    # every step reports the confidence it ended at
    conf = [i["confidence"] for *_, i in steps]
    np.testing.assert_allclose(np.diff([1.0 / k, *conf]), [r for r, *_ in steps], atol=1e-6)
    top = info["top5"]
    assert len(top) == 5 and all(p >= q for (_, p), (_, q) in zip(top, top[1:], strict=False))
    if info["object_id"] in [c for c, _ in top]:
        assert dict(top)[info["object_id"]] == pytest.approx(info["confidence"])
    else:
        assert info["confidence"] <= top[-1][1]


def test_recognition_threshold_terminates_and_env_stays_usable():
    env = gym.make(
        "fistd/TactileExplore-v0",
        reward="recognition",
        observe_variance=False,
        confidence_threshold=0.01,
        max_touches=8,
    ).unwrapped
    steps = run_episode(env, 8)
    # 1/24 > 0.01: the first step already passes the threshold
    assert len(steps) == 1 and steps[0][1] and not steps[0][2]
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.zeros(4, np.float32))
    env.reset(seed=3)
    env.step(np.zeros(4, np.float32))


def test_recognition_needs_objects_of_the_support_set():
    classes = Recognizer.default().classes
    outside = next(i for i in objects.available() if i not in classes)
    with pytest.raises(ValueError, match="not in the classifier's support set; valid: "):
        gym.make("fistd/TactileExplore-v0", object_id=outside, reward="recognition")
    with pytest.raises(ValueError, match=r"confidence_threshold must be in \(0, 1\]"):
        gym.make("fistd/TactileExplore-v0", reward="recognition", confidence_threshold=1.5)


@pytest.mark.parametrize("object_id", ["025_mug", "002_master_chef_can"])
def test_model_grasp_source_recognises_then_plans_on_the_model_or_on_ugpis(object_id):
    # The mug is in the support set, the can is not: the env's recognition must decide as
    # fistd.Recognizer does on the same cloud (same weights, targets and registration), then plan
    # on the registered CAD model (16,384 samples) or on the uGPIS surface (also 16,384).
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id=object_id,
        reward="grasp",
        grasp_source="model",
        observe_variance=False,
        max_touches=96,
    ).unwrapped
    reward, _, truncated, info = run_episode(env, 96)[-1]
    a = info["grasp_attempt"]
    cloud = env.tactile_cloud()
    assert truncated and 3 <= len(cloud["points"]) <= 512  # the classifier sees the whole cloud
    rec = Recognizer().recognize(cloud["points"], cloud["normals"])
    assert a["source"] == "model" and a["cloud_points"] == 16384
    assert a["recognised"] == (rec.object_id if rec.success else None)
    assert (a["recognised"] == "025_mug") == (object_id == "025_mug")
    assert reward == float(a["success"])


def test_model_grasp_source_needs_readable_weights():
    with pytest.raises(Exception, match="nowhere.safetensors"):
        gym.make(
            "fistd/TactileExplore-v0",
            reward="grasp",
            grasp_source="model",
            classifier_weights="/nowhere.safetensors",
        )
