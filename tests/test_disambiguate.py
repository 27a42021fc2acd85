"""Touch selection by the support set: the probe-travel predictor, the posterior over registered
candidates, and the ``disambiguate`` policy."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd import _core
from fistd import objects as library
from fistd.disambiguate import Disambiguate, poke_lines
from fistd.policies import SpreadPokes, fibonacci_directions, poke_action
from fistd.recognition import Recognizer
from fistd.recognition.recognizer import SUPPORT_SET
from scipy.spatial.transform import Rotation


def world_to_model(pose7):
    """The 4×4 world → object-frame map of an ``info["object_pose"]`` (object frame → world)."""
    r = Rotation.from_quat(pose7[3:]).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ pose7[:3]
    return m


@pytest.fixture(scope="module")
def mug_env():
    env = gym.make("fistd/TactileExplore-v0", objects=["025_mug"], observe_variance=False, max_touches=64)
    yield env
    env.close()


def test_predicted_travel_is_what_the_env_senses_at_the_true_pose(mug_env):
    # The true object at its true pose as the hypothesis: the predictor must give the env's own
    # probe casts (an independent code path: the env's rapier world), hits and misses alike.
    _, info = mug_env.reset(seed=3)
    u = mug_env.unwrapped
    pred = _core.ProbePredictor([library.load("025_mug")], u.probe_radius)
    rng = np.random.default_rng(0)
    actions = np.stack(
        [poke_action(s, tuple(rng.normal(scale=0.3, size=2))) for s in fibonacci_directions(40)]
    )
    starts, dirs, lengths = poke_lines(actions, u.workspace_radius)
    got = pred.travel([0], world_to_model(info["object_pose"])[None], starts, dirs, lengths)[0]
    want = np.array(
        [u.cast_spheres(s[None], d[None], n)[0] for s, d, n in zip(starts, dirs, lengths, strict=True)]
    )
    assert np.isfinite(want).sum() >= 10 and np.isinf(want).sum() >= 3  # both kinds are tested
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-6)


def test_poke_lines_are_the_paths_the_env_pokes_along(mug_env):
    # Each action's line runs from the side it encodes towards the centre, and after the poke the
    # probe centre rests where the line first meets the object, or at the line's end on a miss.
    # Some aims lie outside [-1, 1]: the env clips them, and so must the lines.
    mug_env.reset(seed=5)
    u = mug_env.unwrapped
    rng = np.random.default_rng(2)
    sides = fibonacci_directions(16)
    actions = np.stack([poke_action(s, tuple(rng.normal(scale=0.5, size=2))) for s in sides])
    starts, dirs, lengths = poke_lines(actions, u.workspace_radius)
    np.testing.assert_allclose(dirs, -sides, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(starts, axis=1), u.workspace_radius, rtol=1e-9)
    hits = 0
    for a, s, d, n in zip(actions, starts, dirs, lengths, strict=True):
        travel = min(u.cast_spheres(s[None], d[None], n)[0], n)
        hits += travel < n
        obs, *_ = mug_env.step(a)
        np.testing.assert_allclose(obs["probe"] * u.workspace_radius, s + travel * d, atol=2e-4)
    assert 0 < hits < len(actions)  # both kinds are tested
    with pytest.raises(ValueError, match=r"shape \(M, 4\)"):
        poke_lines(np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="radius"):
        poke_lines(np.zeros((1, 4)), 0.0)
    with pytest.raises(ValueError, match="finite"):
        poke_lines(np.full((1, 4), np.nan), 0.1)


def test_the_predictor_refuses_bad_input_and_names_what_is_valid():
    pred = _core.ProbePredictor([library.load("025_mug")], 0.005)
    one = np.zeros((1, 3))
    d = np.array([[0.0, 0.0, -1.0]])
    length = np.array([0.2])
    with pytest.raises(ValueError, match="below 1"):
        pred.travel([1], np.eye(4)[None], one, d, length)
    with pytest.raises(ValueError, match=r"shape \(1, 4, 4\)"):
        pred.travel([0], np.stack([np.eye(4)] * 2), one, d, length)
    shear = np.eye(4)
    shear[0, 1] = 0.3
    with pytest.raises(ValueError, match="rotation"):
        pred.travel([0], shear[None], one, d, length)
    with pytest.raises(ValueError, match="must not be zero"):
        pred.travel([0], np.eye(4)[None], one, np.zeros((1, 3)), length)
    with pytest.raises(ValueError, match="same length"):
        pred.travel([0], np.eye(4)[None], one, d, np.array([0.2, 0.3]))
    with pytest.raises(ValueError, match="probe_radius"):
        _core.ProbePredictor([library.load("025_mug")], 0.0)
    assert np.isfinite(pred.travel([0], np.eye(4)[None], np.array([[0.0, 0.0, 0.3]]), d, np.array([0.5])))[
        0, 0
    ]


@pytest.fixture(scope="module")
def recognizer():
    return Recognizer()


def spread_cloud(object_id, touches, seed):
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=touches
    )
    env.reset(seed=seed, options={"object_id": object_id})
    p = SpreadPokes(touches, seed=seed)
    for _ in range(touches):
        env.step(p())
    cloud = env.unwrapped.tactile_cloud()
    env.close()
    return cloud["points"], cloud["normals"]


def test_hypotheses_weigh_the_classifier_by_the_registration_fit(recognizer):
    pts, nrm = spread_cloud("025_mug", 24, 7)
    h = recognizer.hypotheses(pts, nrm)
    assert h.best == "025_mug" and abs(h.weights.sum() - 1) < 1e-12
    # The closed form, from the parts it reports.
    logw = np.log(h.classifier) - len(pts) * h.losses / (2 * 0.003**2)
    np.testing.assert_allclose(
        h.weights, np.exp(logw - logw.max()) / np.exp(logw - logw.max()).sum(), rtol=1e-9
    )
    # An uninformative fit (σ huge) leaves the classifier's ranking, renormalised over the top 5.
    flat = recognizer.hypotheses(pts, nrm, sigma=1e3)
    np.testing.assert_allclose(flat.weights, flat.classifier / flat.classifier.sum(), rtol=1e-6)
    # Each registration maps the cloud onto its model: the best one within a few mm.
    rec = recognizer.recognize(pts, nrm)
    assert rec.loss == pytest.approx(float(h.losses[h.object_ids.index(rec.object_id)]))
    with pytest.raises(ValueError, match="sigma"):
        recognizer.hypotheses(pts, nrm, sigma=0.0)
    with pytest.raises(ValueError, match="top_k"):
        recognizer.hypotheses(pts, nrm, top_k=0)


def test_hypotheses_with_several_poses_per_candidate(recognizer):
    # Ten contacts on the large clamp fit several poses: each candidate brings its registration's
    # refined poses, lowest loss first, the first the one-pose hypothesis' own; each pose's loss
    # is the Eq. 1 loss of its transform (recomputed here with scipy's k-d tree on the model's
    # registration points), and the weights are the closed form with the classifier's prior
    # split over the class's poses.
    from scipy.spatial import cKDTree

    pts, nrm = spread_cloud("051_large_clamp", 10, 8000176)
    one = recognizer.hypotheses(pts, nrm)
    h = recognizer.hypotheses(pts, nrm, poses=3)
    assert h.indices == [i for i in one.indices for _ in range(3)]
    np.testing.assert_array_equal(h.transforms[::3], one.transforms)
    np.testing.assert_array_equal(h.losses[::3], one.losses)
    assert (np.diff(h.losses.reshape(5, 3), axis=1) >= 0).all()
    logw = np.log(h.classifier / 3) - len(pts) * h.losses / (2 * 0.003**2)
    np.testing.assert_allclose(
        h.weights, np.exp(logw - logw.max()) / np.exp(logw - logw.max()).sum(), rtol=1e-9
    )
    k = h.object_ids.index("051_large_clamp")
    tree = cKDTree(recognizer._support().points(h.indices[k]))
    angles = []
    for j in range(k, k + 3):
        m = h.transforms[j]
        moved = pts @ m[:3, :3].T + m[:3, 3]  # tactile → model frame, with scale
        scale = h.scales[j]
        d, _ = tree.query(moved)
        assert float(np.mean(d**2)) / scale**2 == pytest.approx(h.losses[j], rel=1e-9)
        angles.append(m[:3, :3] / scale)
    # the poses are not one pose thrice: the best and another differ by a large rotation
    turn = max(np.degrees(np.arccos(np.clip((np.trace(angles[0] @ a.T) - 1) / 2, -1, 1))) for a in angles[1:])
    assert turn > 20
    with pytest.raises(ValueError, match="poses"):
        recognizer.hypotheses(pts, nrm, poses=0)
    with pytest.raises(ValueError, match="refine"):
        recognizer.hypotheses(pts, nrm, poses=4)


def test_oriented_hypotheses_fit_the_contacts_and_their_normals(recognizer):
    # registration="oriented": each pose is rigid (scale 1) and its loss the mean 6-D squared
    # distance to the target's points and normals, recomputed here with scipy's k-d tree; the
    # weights are the same closed form on that loss.
    from scipy.spatial import cKDTree

    pts, nrm = spread_cloud("051_large_clamp", 10, 8000176)
    h = recognizer.hypotheses(pts, nrm, poses=3, registration="oriented")
    assert (np.diff(h.losses.reshape(5, 3), axis=1) >= 0).all()
    np.testing.assert_array_equal(h.scales, 1.0)
    logw = np.log(h.classifier / 3) - len(pts) * h.losses / (2 * 0.003**2)
    np.testing.assert_allclose(
        h.weights, np.exp(logw - logw.max()) / np.exp(logw - logw.max()).sum(), rtol=1e-9
    )
    targets = recognizer._support()
    w = targets.normal_weight
    unit = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    for j in range(len(h.indices)):
        m = h.transforms[j]
        r = m[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0)
        p6, n6 = targets.oriented_points(h.indices[j])
        d, _ = cKDTree(np.hstack([p6, w * n6])).query(np.hstack([pts @ r.T + m[:3, 3], w * unit @ r.T]))
        assert float(np.mean(d**2)) == pytest.approx(h.losses[j], rel=1e-9)
    # pruning on the binned grid: still rigid poses whose losses are the exact 6-D loss
    gridded = targets.configure(oriented_grid=True)
    assert gridded.params["oriented_grid"] and not targets.params["oriented_grid"]
    k = h.indices[0]
    p6, n6 = targets.oriented_points(k)
    tree = cKDTree(np.hstack([p6, w * n6]))
    for m, scale, loss in gridded.register_oriented(pts, nrm, [k], 3)[0]:
        r = np.asarray(m)[:3, :3]
        assert scale == 1.0 and np.linalg.det(r) == pytest.approx(1.0)
        d, _ = tree.query(np.hstack([pts @ r.T + np.asarray(m)[:3, 3], w * unit @ r.T]))
        assert float(np.mean(d**2)) == pytest.approx(loss, rel=1e-9)
    with pytest.raises(ValueError, match="points, oriented"):
        recognizer.hypotheses(pts, nrm, registration="normals")
    with pytest.raises(ValueError, match="points and normals must have the same length"):
        recognizer.hypotheses(pts, nrm[:-1], registration="oriented")
    with pytest.raises(ValueError, match="points, oriented"):
        Disambiguate(16, registration="normals")


def test_oriented_registration_lands_nearer_the_true_pose_on_thin_objects(recognizer):
    # The point of it: after 12 spread pokes on thin and long objects, the true model's
    # registration on the contacts and normals puts the cloud near where the true pose puts it
    # more often than Section III-A's points-only registration does.
    objects = (
        "051_large_clamp",
        "042_adjustable_wrench",
        "031_spoon",
        "033_spatula",
        "032_knife",
        "037_scissors",
    )
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=12
    )
    targets = recognizer._support()
    near = {"points": 0, "oriented": 0}
    for e, obj in enumerate(objects * 2):
        _, info = env.reset(seed=500 + e, options={"object_id": obj})
        p = SpreadPokes(12, seed=500 + e)
        for _ in range(12):
            *_, info = env.step(p())
        cloud = env.unwrapped.tactile_cloud()
        pts, nrm = cloud["points"], cloud["normals"]
        at_truth = (
            pts @ world_to_model(info["object_pose"])[:3, :3].T + world_to_model(info["object_pose"])[:3, 3]
        )
        cls = recognizer.classes.index(obj)
        poses = {
            "points": targets.register(pts, [cls])[0][0],
            "oriented": targets.register_oriented(pts, nrm, [cls], 1)[0][0][0],
        }
        for k, m in poses.items():
            near[k] += np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - at_truth, axis=1).mean() < 5e-3
    env.close()
    # measured: 6 of the 12 against 1
    assert near["oriented"] > near["points"], near
    assert near["oriented"] >= 5, near


def play_checking_the_spread_pokes(env, pol, touches, spread_first, schedule_seed=4):
    """Plays a scissors episode of ``touches`` with ``pol`` (seeded ``schedule_seed``): its first
    ``spread_first`` actions must be ``SpreadPokes``' of the same seed, and every action valid."""
    spread = SpreadPokes(touches, seed=schedule_seed)
    obs, _ = env.reset(seed=11, options={"object_id": "037_scissors"})
    for t in range(touches):
        a = pol(obs)
        if t < spread_first:
            np.testing.assert_array_equal(a, spread())
        assert env.action_space.contains(a)
        obs, *_ = env.step(a)


def test_disambiguate_starts_as_spread_pokes_then_chooses():
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=12
    )
    pol = Disambiguate(12, seed=4, spread_first=6)
    with pytest.raises(RuntimeError, match="bind"):
        pol({})
    play_checking_the_spread_pokes(env, pol.bind(env), 12, 6)
    assert pol.log[:6] == ["spread"] * 6 and "chosen" in pol.log[6:]
    pol.reset()
    assert pol.log == []
    env.close()


def test_disambiguate_refuses_what_it_cannot_predict():
    with pytest.raises(ValueError, match="top_k"):
        Disambiguate(16, top_k=0)
    with pytest.raises(ValueError, match="aim_sigma"):
        Disambiguate(16, aim_sigma=-1)
    table = gym.make("fistd/TactileExplore-v0", objects=["025_mug"], observe_variance=False, table=True)
    with pytest.raises(ValueError, match="table"):
        Disambiguate(16).bind(table)
    table.close()
    move = gym.make(
        "fistd/TactileExplore-v0", objects=["025_mug"], observe_variance=False, action_mode="move"
    )
    with pytest.raises(ValueError, match="poke"):
        Disambiguate(16).bind(move)
    move.close()


def test_the_harness_runs_it_and_scores_the_posterior():
    from fistd.agents.evaluation import evaluate

    r = evaluate("disambiguate", touches=10, episodes=2, objects=("025_mug", "011_banana"), posterior=True)
    assert r["mean"]["touches_used"] == 10
    assert all(row["top1_posterior"] in (0.0, 1.0) for row in r["per_episode"])
    plain = evaluate("spread", touches=4, episodes=1, objects=("025_mug",))
    assert plain["mean"]["top1_posterior"] is None


def test_a_poke_record_holds_what_each_poke_sensed_and_judges_hypotheses_by_it(mug_env):
    from fistd.disambiguate import PokeRecord, line_of_action
    from fistd.recognition import Hypotheses

    obs, info = mug_env.reset(seed=9)
    u = mug_env.unwrapped
    r = u.workspace_radius
    record = PokeRecord()
    rng = np.random.default_rng(1)
    for side in fibonacci_directions(12):
        aim = tuple(rng.normal(scale=0.6, size=2))
        a = poke_action(side, aim)
        obs, *_ = mug_env.step(a)
        record.add(line_of_action(a, r), obs["probe"] * r)
    start, d, length = (np.array(x) for x in (record.starts, record.directions, record.lengths))
    want = np.array(
        [min(u.cast_spheres(s[None], v[None], l_)[0], l_) for s, v, l_ in zip(start, d, length, strict=True)]
    )
    np.testing.assert_allclose(record.travels, want, atol=1e-4)
    assert (
        0 < sum(t < l_ for t, l_ in zip(record.travels, record.lengths, strict=True)) < 12
    )  # hits and misses
    pred = _core.ProbePredictor([library.load("025_mug")], u.probe_radius)
    true = world_to_model(info["object_pose"])
    off = true.copy()
    off[:3, 3] += [0.0, 0.0, 0.02]  # the same model 2 cm off
    hyp = Hypotheses(
        [0, 0],
        ["true", "off"],
        np.array([0.5, 0.5]),
        np.array([0.5, 0.5]),
        np.stack([true, off]),
        np.ones(2),
        np.zeros(2),
    )
    ll = record.log_likelihood(pred, hyp)
    assert ll[0] > -0.1 and ll[1] < ll[0] - 5


def test_the_env_framework_can_pick_by_the_posterior(recognizer):
    # recognition_rule="posterior": the env's framework picks what Recognizer.hypotheses picks.
    with pytest.raises(ValueError, match="lowest_loss"):
        gym.make("fistd/TactileExplore-v0", objects=["025_mug"], recognition_rule="best")
    kw = dict(objects=list(SUPPORT_SET), observe_variance=False, max_touches=20, reward="grasp")
    env = gym.make("fistd/TactileExplore-v0", grasp_source="model", recognition_rule="posterior", **kw)
    env.reset(seed=21, options={"object_id": "006_mustard_bottle"})
    p = SpreadPokes(20, seed=21)
    for _ in range(20):
        *_, info = env.step(p())
    cloud = env.unwrapped.tactile_cloud()
    h = recognizer.hypotheses(cloud["points"], cloud["normals"])
    assert info["grasp_attempt"]["recognised"] == h.best == "006_mustard_bottle"
    env.close()
