"""Start an aim policy from the belief-gated check rule: behaviour cloning, for PPO to fine-tune.

    python agents/imitate_rule.py --touches 32 --out agents/runs/gate-bc
    python agents/train_ppo.py --task grasp --aim --aims centre,check --probabilities --touches 32 \
        --resume agents/runs/gate-bc.zip --learning-rate 1e-4 --out agents/runs/gate-ft

The rule is ``benches/aim_rule.py``'s "check after K if G": spread's pokes, and from poke K on a
check of the planned grasp's finger paths while the classifier's most probable object is one of
G (default the bowl, where the check pays; docs/agents.md). PPO on the grasp reward does not find
that gate by itself (docs/agents.md, "PPO does not find the gate"), so this script writes it into
a fresh PPO policy of ``train_ppo.py``'s architecture (``--aim --aims centre,check
--probabilities``): it rolls the rule out on the training seeds, in the native batched env, some
slots on the gate's objects alone (``--gate-slots``, since the rule checks on one object in 24),
and fits the policy's action distribution to the rule's choices by class-balanced cross-entropy
(behaviour cloning; Pomerleau 1989; as a start for RL, e.g. Rajeswaran et al., RSS 2018). The
value head is left to PPO. The checkpoint and its sidecar load like any ``train_ppo.py`` one:
``agents/evaluate.py --policy <out>.zip`` and ``train_ppo.py --resume <out>.zip``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import train_ppo as tp  # agents/ is on the path when this script runs

AIMS = ["centre", "check"]


def rule_actions(obs: dict[str, np.ndarray], touches: int, after: int, gate: list[int]) -> np.ndarray:
    """The rule's aim for each env of a batched observation: 1 (check) once ``after`` pokes are
    spent and the classifier's top-1 is in ``gate``, else 0 (centre)."""
    spent = np.rint(np.asarray(obs["budget"])[:, 0] * touches) >= after
    named = np.isin(np.argmax(np.asarray(obs["probabilities"]), axis=1), gate)
    return (spent & named).astype(np.int64)


def rollouts(venv, episodes: int, touches: int, after: int, gate: list[int]) -> tuple[dict, np.ndarray]:
    """``episodes`` episodes per env slot of the rule in ``venv``: the observations and actions."""
    obs = venv.reset()
    keep: dict[str, list[np.ndarray]] = {k: [] for k in obs}
    acts = []
    for _ in range(episodes * touches):
        a = rule_actions(obs, touches, after, gate)
        for k, v in obs.items():
            keep[k].append(np.array(v))
        acts.append(a)
        obs, *_ = venv.step(a)
    return {k: np.concatenate(v) for k, v in keep.items()}, np.concatenate(acts)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--touches", type=int, default=32)
    p.add_argument("--after", type=int, default=None, help="pokes before the first check (3/4 of --touches)")
    p.add_argument("--gate", default="024_bowl", help="comma-separated objects the rule checks (024_bowl)")
    p.add_argument("--episodes", type=int, default=12, help="rule episodes per env slot (12)")
    p.add_argument("--n-envs", type=int, default=tp.N_ENVS)
    p.add_argument("--gate-slots", type=int, default=4, help="env slots on the gate's objects alone (4)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("agents/runs/gate-bc"))
    a = p.parse_args()
    from fistd.recognition.recognizer import SUPPORT_SET

    gate_names = a.gate.split(",")
    if not set(gate_names) <= set(SUPPORT_SET):
        p.error(f"--gate: {sorted(set(gate_names) - set(SUPPORT_SET))} not in the support set")
    if a.touches < 2 or a.episodes < 1 or not 0 <= a.gate_slots < a.n_envs or a.epochs < 1:
        p.error("--touches >= 2, --episodes and --epochs >= 1, 0 <= --gate-slots < --n-envs")
    after = a.after if a.after is not None else (3 * a.touches) // 4
    gate = [list(SUPPORT_SET).index(g) for g in gate_names]

    import torch
    from fistd.agents.aim import vec_spread_aim
    from fistd.agents.extractor import TactileCloudExtractor
    from fistd.agents.sb3 import make_sb3_vec_env
    from stable_baselines3 import PPO

    torch.manual_seed(a.seed)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    kw = tp.env_kwargs("grasp", a.touches, None, False, True)
    slots = [(a.n_envs - a.gate_slots, kw), (a.gate_slots, kw | {"objects": gate_names})]
    obs_parts, act_parts = [], []
    for i, (n, env_kw) in enumerate(slots):
        if n == 0:
            continue
        base = make_sb3_vec_env(n, seed=a.seed + 1000 * i, **env_kw)
        venv = vec_spread_aim(base, seed=a.seed + i, aims=AIMS)
        o, y = rollouts(venv, a.episodes, a.touches, after, gate)
        obs_parts.append(o)
        act_parts.append(y)
        if i == 0:
            policy_kwargs = dict(
                features_extractor_class=TactileCloudExtractor,
                features_extractor_kwargs=dict(point_width=tp.POINT_WIDTH),
                net_arch=tp.NET_ARCH,
            )
            model = PPO("MultiInputPolicy", venv, policy_kwargs=policy_kwargs, **tp.ppo_settings(seed=a.seed))
    data = {k: np.concatenate([o[k] for o in obs_parts]) for k in obs_parts[0]}
    y = np.concatenate(act_parts)
    n = len(y)
    counts = np.bincount(y, minlength=2)
    if counts.min() == 0:
        raise SystemExit(f"the rule chose only one aim in {n} pokes ({counts}): nothing to imitate")
    weights = torch.tensor(n / (2.0 * counts), dtype=torch.float32)  # each aim weighs half the loss
    policy = model.policy
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    rng = np.random.default_rng(a.seed)
    for epoch in range(a.epochs):
        total = 0.0
        for idx in np.array_split(rng.permutation(n), max(1, n // tp.BATCH_SIZE)):
            obs_t, _ = policy.obs_to_tensor({k: v[idx] for k, v in data.items()})
            act_t = torch.as_tensor(y[idx])
            _, log_prob, _ = policy.evaluate_actions(obs_t, act_t)
            loss = -(weights[act_t] * log_prob).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss) * len(idx)
        if epoch in (0, a.epochs - 1):
            print(f"epoch {epoch + 1}: weighted cross-entropy {total / n:.4f}")
    with torch.no_grad():
        pred = np.concatenate(
            [
                policy.get_distribution(policy.obs_to_tensor({k: v[idx] for k, v in data.items()})[0])
                .distribution.probs.argmax(dim=1)
                .numpy()
                for idx in np.array_split(np.arange(n), max(1, n // 1024))
            ]
        )
    agree = {name: float((pred[y == k] == k).mean()) for k, name in enumerate(AIMS)}
    print(
        f"{n} pokes, {counts[1]} checks; the policy's argmax agrees with the rule on "
        + ", ".join(f"{100 * v:.1f} % of its {k} pokes" for k, v in agree.items())
    )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(a.out.with_suffix(".zip")))
    meta = {
        "algo": "PPO",
        "task": "grasp",
        "seed": a.seed,
        "imitated": {"rule": f"check after {after} if {a.gate}", "pokes": n, "checks": int(counts[1])},
        "imitation_agreement": agree,
        "hyperparameters": {"net_arch": tp.NET_ARCH, "n_envs": a.n_envs, "point_width": tp.POINT_WIDTH},
        "aim": {"aims": AIMS, "cost": 0.0},
        "env_kwargs": {k: v for k, v in kw.items() if k != "objects"},
        "objects": list(kw["objects"]),
        "timesteps": 0,
        "wall_seconds": round(time.perf_counter() - t0, 1),
    }
    a.out.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    print(f"saved {a.out.with_suffix('.zip')} ({meta['wall_seconds']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
