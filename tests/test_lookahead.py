"""One-touch lookahead on the classifier's verdict: the predicted contacts, the policy's scores
against what the env then senses and classifies, and its refusals."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd import _core
from fistd import objects as library
from fistd.disambiguate import Disambiguate, _support, poke_lines, recognisable
from fistd.lookahead import Lookahead
from fistd.policies import SpreadPokes, fibonacci_directions, poke_action
from fistd.recognition import DEFAULT_WEIGHTS, Hypotheses
from fistd.recognition.recognizer import SUPPORT_SET
from test_disambiguate import play_checking_the_spread_pokes, world_to_model


def make_env(touches):
    return gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=touches
    )


def test_predicted_contacts_are_what_the_env_records_at_the_true_pose():
    # The true model at its true pose as the hypothesis: each predicted contact must be the point
    # and normal the env's sensor records for that poke (an independent path: the env's rapier
    # world and its contact buffer), and a predicted miss a poke that records nothing.
    env = make_env(40)
    _, info = env.reset(seed=3, options={"object_id": "025_mug"})
    u = env.unwrapped
    pred = _core.ProbePredictor([library.load("025_mug")], u.probe_radius)
    rng = np.random.default_rng(0)
    actions = np.stack(
        [poke_action(s, tuple(rng.normal(scale=0.3, size=2))) for s in fibonacci_directions(30)]
    )
    starts, dirs, lengths = poke_lines(actions, u.workspace_radius)
    truth = world_to_model(info["object_pose"])[None]
    travel, points, normals = pred.contacts([0], truth, starts, dirs, lengths)
    np.testing.assert_array_equal(travel, pred.travel([0], truth, starts, dirs, lengths))
    hits = 0
    for m, a in enumerate(actions):
        before = len(u.tactile_cloud()["points"])
        env.step(a)
        cloud = u.tactile_cloud()
        if np.isinf(travel[0, m]):
            assert np.isnan(points[0, m]).all() and np.isnan(normals[0, m]).all()
            assert len(cloud["points"]) == before
            continue
        hits += 1
        assert len(cloud["points"]) == before + 1
        np.testing.assert_allclose(points[0, m], cloud["points"][-1], atol=1e-6)
        np.testing.assert_allclose(normals[0, m], cloud["normals"][-1], atol=1e-6)
    assert 8 <= hits < len(actions)  # both kinds are tested
    with pytest.raises(ValueError, match="below 1"):
        pred.contacts([1], np.eye(4)[None], starts[:1], dirs[:1], lengths[:1])
    env.close()


def spread_then(env, seed, object_id, first, extra=None):
    """``first`` spread pokes of a 16-touch schedule (and one more action), from a fresh reset."""
    obs, info = env.reset(seed=seed, options={"object_id": object_id})
    p = SpreadPokes(16, seed=seed)
    for _ in range(first):
        obs, *_ = env.step(p())
    if extra is not None:
        obs, *_ = env.step(extra)
    return obs, info


def test_a_score_is_the_classifier_after_the_poke_when_the_hypothesis_is_the_truth():
    # One hypothesis, the truth: the score of a candidate must be what the classifier (draw 0,
    # today's cloud, then what the poke added) says of the true class after really poking it —
    # replayed from the same reset — or of today's cloud when the poke misses.
    env = make_env(16)
    pol = Lookahead(16, seed=0, classifier_seeds=1).bind(env)
    obs, info = spread_then(env, 21, "037_scissors", 8)
    u = env.unwrapped
    rec, _ = _support(str(DEFAULT_WEIGHTS), u.probe_radius)
    cls = rec.classes.index("037_scissors")
    cloud = u.tactile_cloud()
    hyp = Hypotheses(
        indices=[cls],
        object_ids=["037_scissors"],
        weights=np.array([1.0]),
        classifier=np.array([1.0]),
        transforms=world_to_model(info["object_pose"])[None],
        scales=np.ones(1),
        losses=np.zeros(1),
    )
    rng = np.random.default_rng(4)
    sides = fibonacci_directions(8)
    actions = np.stack([poke_action(s, tuple(rng.normal(scale=0.2, size=2))) for s in sides])
    scores = pol._scores(hyp, actions, cloud["points"], cloud["normals"])
    # With two draws (the default), the mean of the draws' verdicts.
    scores2 = Lookahead(16, seed=0).bind(env)._scores(hyp, actions, cloud["points"], cloud["normals"])
    # The top-1 utility: that mean, plus 1 where the draws' mean names the true class.
    top1 = Lookahead(16, seed=0, utility="top1").bind(env)
    scores3 = top1._scores(hyp, actions, cloud["points"], cloud["normals"])
    n = len(cloud["points"])
    misses = named = 0
    for a, score, score2, score3 in zip(actions, scores, scores2, scores3, strict=True):
        spread_then(env, 21, "037_scissors", 8, extra=a)
        after = u.tactile_cloud()
        misses += len(after["points"]) == n
        want = []
        for draw in (0, 1):
            state = _core.IncrementalClassifier(rec.net, draw)
            state.add(cloud["points"], cloud["normals"])
            state.add(after["points"][n:], after["normals"][n:])
            want.append(np.asarray(state.probabilities(), np.float64))
        mean = np.mean(want, axis=0)
        assert score == pytest.approx(want[0][cls], abs=1e-4)
        assert score2 == pytest.approx(mean[cls], abs=1e-4)
        right = int(np.argmax(mean) == cls)
        named += right
        assert score3 == pytest.approx(mean[cls] + right, abs=1e-4)
    assert 0 < misses < len(actions)  # both kinds are tested
    assert named > 0  # the top-1 term is exercised
    env.close()


def test_lookahead_starts_as_spread_pokes_then_chooses_every_poke():
    env = make_env(12)
    pol = Lookahead(12, seed=4, spread_first=6, candidates=24)
    with pytest.raises(RuntimeError, match="Lookahead.bind"):
        pol({})
    play_checking_the_spread_pokes(env, pol.bind(env), 12, 6)
    assert pol.log == ["spread"] * 6 + ["chosen"] * 6
    env.close()


def test_lookahead_refuses_bad_settings_and_names_them():
    with pytest.raises(ValueError, match="classifier_seeds"):
        Lookahead(16, classifier_seeds=0)
    with pytest.raises(ValueError, match="min_weight"):
        Lookahead(16, min_weight=1.0)
    with pytest.raises(ValueError, match="top_k"):
        Lookahead(16, top_k=0)
    with pytest.raises(ValueError, match="probability, top1"):
        Lookahead(16, utility="entropy")
    for bad in (4, 2.5, True):
        with pytest.raises(ValueError, match=r"poses must be an integer in 1\.\.3"):
            Lookahead(16, poses=bad)


def test_a_tight_cloud_is_poked_by_the_schedule_not_recognised():
    # A few contacts within 1 mm cannot be registered: the policies go on with the schedule
    # instead of failing (with no spread pokes first, the second poke can meet such a cloud).
    assert not recognisable(np.array([[0.0, 0.0, 0.0], [1e-4, 0.0, 0.0], [0.0, 2e-4, 0.0]]))
    assert recognisable(np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]))
    assert not recognisable(np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]))
    env = make_env(4)
    for pol in (Disambiguate(4, seed=0, spread_first=0), Lookahead(4, seed=0, spread_first=0, candidates=8)):
        pol.bind(env)
        obs, _ = env.reset(seed=1, options={"object_id": "025_mug"})
        for _ in range(4):
            obs, *_ = env.step(pol(obs))
        assert pol.log[0] == "spread"
    env.close()


def test_the_harness_runs_it():
    from fistd.agents.evaluation import evaluate

    r = evaluate("lookahead", touches=10, episodes=2, objects=("025_mug", "011_banana"), posterior=True)
    assert r["mean"]["touches_used"] == 10 and r["mean"]["top1"] is not None


def test_probabilities_if_added_are_each_contact_added_alone_and_leave_the_state():
    from fistd.recognition import Recognizer

    net = Recognizer().net
    rng = np.random.default_rng(3)
    pts, nrm = rng.normal(scale=0.04, size=(12, 3)), rng.normal(size=(12, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    extra, extra_n = rng.normal(scale=0.04, size=(5, 3)), np.tile([[0.0, 0.0, 1.0]], (5, 1))
    state = _core.IncrementalClassifier(net, 7)
    state.add(pts, nrm)
    before = state.probabilities()
    rows = state.probabilities_if_added(extra, extra_n)
    assert rows.shape == (5, len(net.classes)) and rows.dtype == np.float32
    for j in range(5):
        fresh = _core.IncrementalClassifier(net, 7)
        fresh.add(pts, nrm)
        fresh.add(extra[j : j + 1], extra_n[j : j + 1])
        np.testing.assert_allclose(rows[j], fresh.probabilities(), atol=1e-6)
    assert not np.allclose(rows[0], rows[1])  # the candidates do differ
    np.testing.assert_array_equal(state.probabilities(), before)
    assert len(state) == 12
    with pytest.raises(ValueError, match="finite"):
        state.probabilities_if_added(np.full((1, 3), np.nan), extra_n[:1])
    with pytest.raises(ValueError, match="same length"):
        state.probabilities_if_added(extra, extra_n[:2])


def greedy_farthest(dirs, k):
    """The first ``k`` sides of a greedy farthest-point walk from side 0 (an independent loop)."""
    chosen = [0]
    while len(chosen) < k:
        best, pick = np.inf, None
        for j in range(len(dirs)):
            if j in chosen:
                continue
            near = max(float(dirs[j] @ dirs[c]) for c in chosen)
            if near < best - 1e-12:
                best, pick = near, j
        chosen.append(pick)
    return chosen


def test_side_lookahead_spreads_over_the_lattice_then_picks_the_best_unused_side():
    from fistd.agents.sides import SideChoice
    from fistd.lookahead import SideLookahead

    base = make_env(12)
    pol = SideLookahead(12, n_sides=32, spread_first=6).bind(base)
    env = SideChoice(base, 32)
    obs, _ = env.reset(seed=5, options={"object_id": "011_banana"})
    sides = []
    for _ in range(12):
        scores, kind = pol.side_scores(obs)
        assert np.isneginf(scores[obs["sides_used"] > 0.5]).all()
        assert np.isfinite(scores[obs["sides_used"] < 0.5]).all()
        side = int(np.argmax(scores))
        if kind == "chosen":  # the expected probability of the truth
            assert 0.0 <= scores[side] <= 1.0
        pol.took(side, kind)
        sides.append(side)
        obs, *_ = env.step(side)
    assert sides[:6] == greedy_farthest(fibonacci_directions(32), 6)
    assert len(set(sides)) == 12
    assert pol.log == ["spread"] * 6 + ["chosen"] * 6
    # what it recorded is the lines the env poked
    starts, dirs, _ = poke_lines(pol.table[sides], base.unwrapped.workspace_radius)
    np.testing.assert_allclose(np.array(pol.record.starts), starts[:-1])
    np.testing.assert_allclose(np.array(pol.record.directions), dirs[:-1])
    env.close()


def test_side_lookahead_labels_the_states_another_policy_reached():
    # DAgger's use: the sides poked are another policy's, not the teacher's argmax; the teacher
    # records them, scores only the sides left, and acting by its own argmax gives its own episode.
    from fistd.agents.sides import SideChoice
    from fistd.lookahead import SideLookahead

    base = make_env(10)
    pol = SideLookahead(10, spread_first=4).bind(base)
    env = SideChoice(base, 32)
    obs, _ = env.reset(seed=6, options={"object_id": "025_mug"})
    other = [31, 0, 16, 8, 24, 4, 12, 20, 28, 2]
    for side in other:
        scores, kind = pol.side_scores(obs)
        assert np.isneginf(scores[other[: other.index(side)]]).all()
        pol.took(side, kind)
        obs, *_ = env.step(side)
    assert pol.log == ["spread"] * 4 + ["chosen"] * 6
    assert np.flatnonzero(pol.used).tolist() == sorted(other)
    with pytest.raises(ValueError, match="n_sides"):
        SideLookahead(16, n_sides=1)
    with pytest.raises(ValueError, match=r"0\.\.31"):
        pol.took(32, "chosen")
    with pytest.raises(ValueError, match="'spread' or 'chosen'"):
        pol.took(3, "settled")
    env.close()


def test_the_harness_runs_the_side_lookahead_through_the_side_choice_wrapper():
    from fistd.agents.evaluation import evaluate

    r = evaluate("lookahead-sides", touches=10, episodes=2, objects=("025_mug", "011_banana"))
    assert r["mean"]["touches_used"] == 10 and r["mean"]["top1"] is not None
