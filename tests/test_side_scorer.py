"""The shared side scorer (fistd.agents.side_scorer): its per-side features against a plain
per-side loop, the scorer's equivariance, and a MaskablePPO round trip through the harness."""

import fistd  # noqa: F401
import numpy as np
import pytest
import torch
from fistd.agents.side_scorer import SIDE_FEATURES, _SideScorer, side_features
from fistd.policies import fibonacci_directions


def _loop_features(points, normals, mask, used, dirs):
    """The module doc's features, side by side and contact by contact."""
    rows = []
    live = [i for i in range(len(mask)) if mask[i] > 0.5]
    for k, d in enumerate(dirs):
        row = list(d) + [used[k]]
        cos_used = [d @ dirs[j] for j in range(len(dirs)) if used[j] > 0.5]
        row.append(max(cos_used) if cos_used else -1.0)
        if live:
            dist = [np.linalg.norm(points[i] - (points[i] @ d) * d) for i in live]
            best = live[int(np.argmin(dist))]
            facing = [normals[i] @ d for i in live]
            row += [min(dist), points[best] @ d, np.mean([f > 0.5 for f in facing]), max(facing)]
        else:
            row += [2.0, 0.0, 0.0, 0.0]
        rows.append(row)
    return np.array(rows)


@pytest.mark.parametrize("n_contacts", [0, 1, 7])
def test_side_features_equal_a_per_side_loop(n_contacts):
    rng = np.random.default_rng(n_contacts)
    n, cap = 12, 10
    dirs = fibonacci_directions(n)
    points = rng.uniform(-0.6, 0.6, (2, cap, 3))
    normals = rng.normal(size=(2, cap, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    mask = np.zeros((2, cap))
    mask[:, :n_contacts] = 1.0
    points[mask < 0.5] = 0.0  # padding as the env writes it
    used = (rng.uniform(size=(2, n)) < 0.3).astype(float)
    used[1] = 0.0  # nothing poked yet
    t = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    got = side_features(t(points), t(normals), t(mask), t(used), t(dirs)).numpy()
    assert got.shape == (2, n, SIDE_FEATURES)
    for b in range(2):
        want = _loop_features(points[b], normals[b], mask[b], used[b], dirs)
        np.testing.assert_allclose(got[b], want, atol=1e-5)


def test_the_scorer_rates_each_side_by_its_own_features():
    # the same network for every side: permuting the sides' features permutes the logits
    torch.manual_seed(0)
    scorer = _SideScorer(context_dim=5, n_sides=6)
    for p in scorer.parameters():
        torch.nn.init.normal_(p)
    g = torch.randn(3, 5)
    s = torch.randn(3, 6, SIDE_FEATURES)
    perm = torch.tensor([4, 0, 5, 1, 3, 2])
    out = scorer(torch.cat([g, s.flatten(1)], dim=1))
    out_perm = scorer(torch.cat([g, s[:, perm].flatten(1)], dim=1))
    torch.testing.assert_close(out_perm, out[:, perm])
    # and a side's logit depends on the context, not only on its own features
    assert not torch.allclose(scorer(torch.cat([g + 1.0, s.flatten(1)], dim=1)), out)


def test_a_side_scorer_agent_trains_saves_and_evaluates(tmp_path):
    from fistd.agents.evaluation import evaluate, load_trained
    from fistd.agents.sb3 import make_sb3_vec_env
    from fistd.agents.side_scorer import SideScoringPolicy, _SideScorer
    from fistd.agents.sides import vec_side_choice
    from sb3_contrib import MaskablePPO

    venv = vec_side_choice(make_sb3_vec_env(2, seed=0, max_touches=4, observe_variance=False), 8)
    model = MaskablePPO(
        SideScoringPolicy,
        venv,
        n_steps=8,
        batch_size=8,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs=dict(features_extractor_kwargs=dict(point_width=16), scorer_hidden=24),
    )
    assert isinstance(model.policy.action_net, _SideScorer)
    assert model.policy.action_net.context.out_features == 24
    # the optimizer trains the scorer that replaced SB3's linear head
    owned = {id(p) for group in model.policy.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in owned for p in model.policy.action_net.parameters())
    before = [p.detach().clone() for p in model.policy.action_net.parameters()]
    model.learn(16)
    after = list(model.policy.action_net.parameters())
    assert any(not torch.equal(a, p) for a, p in zip(before, after, strict=True))
    path = tmp_path / "scorer.zip"
    model.save(path)
    (tmp_path / "scorer.json").write_text(
        '{"algo": "MaskablePPO", "sides": {"n_sides": 8}, "env_kwargs": {}}'
    )
    assert MaskablePPO.load(path).policy.action_net.context.out_features == 24  # the width is kept
    policy = load_trained(str(path))
    r = evaluate(policy, "recognition", touches=4, episodes=2)
    assert r["mean"]["touches_used"] == 4.0
