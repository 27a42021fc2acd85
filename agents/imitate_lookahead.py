"""Distil the lookahead planner into a side-scoring network: DAgger on the side-choice env.

    python agents/imitate_lookahead.py --out agents/runs/lookahead-dagger
    python agents/evaluate.py --policy agents/runs/lookahead-dagger.zip --against spread \
        --against-touches 32 --reward recognition=1,correct=1 --touches 16 --episodes 480

The teacher is ``fistd.lookahead.SideLookahead``: on the 32-side lattice of ``train_ppo.py
--sides 32``, 8 spread pokes, then the unused side after which the classifier's expected
probability of the truth is highest, the expectation taken over the support set's registered
hypotheses (docs/agents.md). It registers CAD models and classifies predicted clouds for every
choice. The student is ``train_ppo.py --sides 32 --maskable --side-scorer --probabilities``'s
network (``fistd.agents.side_scorer``): it reads the observation alone (contacts, normals, the
classifier's belief, the sides used) and chooses in one forward pass, without registering
anything.

DAgger (Ross, Gordon and Bagnell, AISTATS 2011): round 0 rolls the teacher out; every later
round rolls out the student trained so far (its masked argmax), with the teacher scoring every
side of every state the student reached, so the student learns to recover from its own
mistakes. Each round adds its states to the data, and the student is trained on all of it. The
loss is the cross-entropy of the student's masked side distribution against the teacher's
scores as a distribution, ``softmax(score / tau)`` over the unused sides (the spread pokes: the
farthest sides, ties shared). Episodes run in ``--workers`` processes (spawned, not forked: the
extension's thread pool does not survive ``fork``), on seeds 10,000,000 on, which no evaluation
uses. After each round the student is evaluated on the training evaluation seeds (2,000,000 on,
as ``train_ppo.py`` does), and the checkpoint loads like any ``train_ppo.py`` one
(``agents/evaluate.py --policy <out>.zip``; ``train_ppo.py --resume <out>.zip`` fine-tunes it
with PPO). The states and the teacher's scores so far are kept in ``<out>.data.npz``.
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
import train_ppo as tp  # agents/ is on the path when this script runs

#: Where the rollouts' episode seeds start: far from the harness's 1,000,000 (held-out) and
#: 2,000,000 (training evaluations) and from the envs' own training seeds.
DATA_SEED = 10_000_000


def teacher_targets(scores: np.ndarray, kinds: np.ndarray, tau: float) -> np.ndarray:
    """``(S, n)`` target distributions from the teacher's side scores ``(S, n)`` (``-inf`` on used
    sides): for a "chosen" state ``softmax(score / tau)``, for a "spread" state the best-scoring
    sides shared equally."""
    finite = np.isfinite(scores)
    z = np.where(finite, scores, -np.inf)
    best = z.max(axis=1, keepdims=True)
    spread = (kinds == "spread")[:, None]
    soft = np.where(finite, np.exp((np.where(finite, z, 0.0) - best) / tau), 0.0)
    ties = (z >= best - 1e-9) & finite
    t = np.where(spread, ties.astype(np.float64), soft)
    return t / t.sum(axis=1, keepdims=True)


def _rollouts(job: dict) -> dict:
    """One worker's episodes: the observations the acting policy reached, the teacher's scores
    there and each state's episode seed, and each episode's verdict."""
    import fistd  # noqa: F401
    import gymnasium as gym
    import torch
    from fistd.agents.sides import unused_sides
    from fistd.lookahead import SideLookahead

    torch.set_num_threads(1)
    env = gym.make("fistd/TactileExplore-v0", **job["env_kwargs"])
    teacher = SideLookahead(job["touches"], n_sides=job["n_sides"]).bind(env)
    env = teacher.wrap(env)
    student = None
    if job["student"] is not None:
        from sb3_contrib import MaskablePPO

        student = MaskablePPO.load(job["student"], device="cpu")
    keep: dict[str, list] = {}
    scores, kinds, correct, episode = [], [], [], []
    objects = job["objects"]
    for seed in job["seeds"]:
        obs, _ = env.reset(seed=seed, options={"object_id": objects[seed % len(objects)]})
        teacher.reset()
        done, info = False, {}
        while not done:
            s, kind = teacher.side_scores(obs)
            for k, v in obs.items():
                keep.setdefault(k, []).append(np.array(v))
            scores.append(s)
            kinds.append(kind)
            episode.append(seed)
            if student is None:
                side = int(np.argmax(s))
            else:
                side = int(
                    student.predict(obs, deterministic=True, action_masks=unused_sides(obs["sides_used"]))[0]
                )
            teacher.took(side, kind)
            obs, _, term, trunc, info = env.step(side)
            done = term or trunc
        correct.append(float(info["correct"]))
    env.close()
    return {
        "obs": {k: np.stack(v) for k, v in keep.items()},
        "scores": np.stack(scores),
        "kinds": np.array(kinds),
        "correct": np.array(correct),
        "episode": np.array(episode),
    }


def collect(pool, episodes: int, first_seed: int, workers: int, **job) -> dict:
    """``episodes`` episodes from seed ``first_seed`` on, split over the pool's workers."""
    chunks = np.array_split(np.arange(first_seed, first_seed + episodes), workers)
    parts = pool.map(_rollouts, [job | {"seeds": [int(s) for s in c]} for c in chunks if len(c)])
    return functools.reduce(merge, parts, None)


def _side_log_probs(policy, obs: dict, idx: np.ndarray):
    """The student's masked log-probabilities of the sides, ``(len(idx), n)`` (a torch tensor),
    at the states ``idx`` of ``obs``; used sides are masked as the harness masks them."""
    import torch
    from fistd.agents.sides import unused_sides

    obs_t, _ = policy.obs_to_tensor({k: v[idx] for k, v in obs.items()})
    dist = policy.get_distribution(obs_t, action_masks=unused_sides(obs["sides_used"][idx]))
    return torch.log_softmax(dist.distribution.logits, dim=1)


def _batches(idx: np.ndarray, size: int) -> list[np.ndarray]:
    return np.array_split(idx, max(1, len(idx) // size))


def fit(policy, obs: dict, targets: np.ndarray, epochs: int, lr: float, rng) -> float:
    """Trains ``policy``'s side distribution towards ``targets`` (soft cross-entropy over the
    unused sides); returns the last epoch's mean loss."""
    import torch

    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    n = len(targets)
    loss_sum = 0.0
    for _ in range(epochs):
        loss_sum = 0.0
        for idx in _batches(rng.permutation(n), tp.BATCH_SIZE):
            logp = _side_log_probs(policy, obs, idx)
            t = torch.as_tensor(targets[idx], dtype=torch.float32)
            loss = -(t * torch.where(t > 0, logp, torch.zeros_like(logp))).sum(dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += loss.item() * len(idx)
    return loss_sum / n


def soft_cross_entropy(policy, obs: dict, targets: np.ndarray) -> np.ndarray:
    """``(S,)``: each state's cross-entropy of the student's masked side distribution against
    its target (the loss :func:`fit` minimises), without training."""
    import torch

    out = []
    with torch.no_grad():
        for idx in _batches(np.arange(len(targets)), 1024):
            logp, t = _side_log_probs(policy, obs, idx).numpy(), targets[idx]
            out.append(-np.where(t > 0, t * logp, 0.0).sum(axis=1))
    return np.concatenate(out)


def entropy(targets: np.ndarray) -> np.ndarray:
    """``(S,)``: the entropy of each target, the least cross-entropy any student can reach."""
    t = np.where(targets > 0, targets, 1.0)
    return -(targets * np.log(t)).sum(axis=1)


def agreement(policy, obs: dict, scores: np.ndarray, kinds: np.ndarray) -> dict[str, float]:
    """On the "chosen" states: the share where the student's masked argmax is the teacher's
    (``agreement``), and what the student's pick and a uniformly random unused side are worth
    below the teacher's best, in the teacher's score (``regret``, ``regret_uniform``)."""
    import torch

    sel = np.flatnonzero(kinds == "chosen")
    if len(sel) == 0:
        return {}
    with torch.no_grad():
        pick = np.concatenate(
            [_side_log_probs(policy, obs, i).argmax(dim=1).numpy() for i in _batches(sel, 1024)]
        )
    s = scores[sel]
    regret, regret_uniform = pick_regret(s, pick)
    return {
        "agreement": float((pick == s.argmax(axis=1)).mean()),
        "regret": regret,
        "regret_uniform": regret_uniform,
    }


def pick_regret(scores: np.ndarray, pick: np.ndarray) -> tuple[float, float]:
    """What the picked sides ``pick`` ``(S,)`` and a uniformly random unused side are worth below
    the best, in the teacher's scores ``(S, n)`` (``-inf`` on used sides), averaged over states."""
    best = scores.max(axis=1)
    free = np.isfinite(scores)
    mean_free = np.where(free, scores, 0.0).sum(axis=1) / free.sum(axis=1)
    regret = float((best - scores[np.arange(len(scores)), pick]).mean())
    return regret, float((best - mean_free).mean())


def merge(a: dict | None, b: dict) -> dict:
    """Two datasets of :func:`collect` as one."""
    if a is None:
        return b
    return {
        "obs": {k: np.concatenate([a["obs"][k], b["obs"][k]]) for k in a["obs"]},
        **{k: np.concatenate([a[k], b[k]]) for k in ("scores", "kinds", "correct", "episode")},
    }


def save_data(path: Path, data: dict) -> None:
    np.savez_compressed(
        path,
        scores=data["scores"],
        kinds=data["kinds"],
        correct=data["correct"],
        episode=data["episode"],
        **{f"obs_{k}": v for k, v in data["obs"].items()},
    )


def load_data(path: Path) -> dict:
    z = np.load(path)
    return {
        "obs": {k[4:]: z[k] for k in z.files if k.startswith("obs_")},
        **{k: z[k] for k in ("scores", "kinds", "correct", "episode")},
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=4, help="DAgger rounds, the teacher's first (4)")
    p.add_argument("--episodes", type=int, default=1440, help="episodes per round (1440)")
    p.add_argument("--touches", type=int, default=tp.TOUCHES)
    p.add_argument("--sides", type=int, default=32)
    p.add_argument("--tau", type=float, default=0.01, help="temperature of the teacher's scores (0.01)")
    p.add_argument("--epochs", type=int, default=8, help="passes over the data after each round (8)")
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--hidden", type=int, default=64, help="width of the side scorer's layers (64)")
    p.add_argument(
        "--data", type=Path, default=None, help="a saved <out>.data.npz as round 0, instead of the teacher's"
    )
    p.add_argument("--eval-episodes", type=int, default=96)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("agents/runs/lookahead-dagger"))
    a = p.parse_args()
    if a.rounds < 1 or a.episodes < 1 or a.epochs < 1 or a.workers < 1 or a.hidden < 1 or not a.tau > 0:
        p.error("--rounds, --episodes, --epochs, --hidden and --workers must be >= 1 and --tau > 0")
    if a.data is not None and not a.data.is_file():
        p.error(f"--data: no file {a.data}")

    import torch
    from fistd.agents.evaluation import evaluate
    from fistd.agents.sb3 import make_sb3_vec_env
    from fistd.agents.side_scorer import SideFeatureExtractor, SideScoringPolicy
    from fistd.agents.sides import vec_side_choice
    from sb3_contrib import MaskablePPO

    torch.manual_seed(a.seed)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    kw = tp.env_kwargs("recognition", a.touches, None, False, True)
    venv = vec_side_choice(make_sb3_vec_env(1, seed=a.seed, **kw), a.sides)
    policy_kwargs = dict(
        features_extractor_class=SideFeatureExtractor,
        features_extractor_kwargs=dict(point_width=tp.POINT_WIDTH),
        net_arch=tp.SIDE_SCORER_ARCH,
        scorer_hidden=a.hidden,
    )
    settings = tp.ppo_settings(seed=a.seed) | dict(ent_coef=0.01)
    model = MaskablePPO(SideScoringPolicy, venv, policy_kwargs=policy_kwargs, **settings)
    out = a.out.with_suffix(".zip")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "algo": "MaskablePPO",
        "task": "recognition",
        "seed": a.seed,
        "hyperparameters": dict(settings)
        | {"net_arch": tp.SIDE_SCORER_ARCH, "n_envs": tp.N_ENVS, "point_width": tp.POINT_WIDTH},
        "sides": {"n_sides": a.sides},
        "side_scorer": True,
        "env_kwargs": {k: v for k, v in kw.items() if k != "objects"},
        "objects": list(kw["objects"]),
        "timesteps": 0,
        "imitated": {
            "teacher": "SideLookahead",
            **{"tau": a.tau, "epochs": a.epochs, "hidden": a.hidden, "rounds": []},
        },
    }
    job = dict(env_kwargs=kw, touches=a.touches, n_sides=a.sides, objects=list(kw["objects"]))
    data: dict | None = None
    rng = np.random.default_rng(a.seed)
    acting = "saved data" if a.data is not None else "teacher"
    with mp.get_context("spawn").Pool(a.workers) as pool:
        for r in range(a.rounds):
            if r == 0 and a.data is not None:
                new = load_data(a.data)
            else:
                student = None if r == 0 else str(out)
                first = DATA_SEED + 100_000 * r
                new = collect(pool, a.episodes, first, a.workers, student=student, **job)
            data = merge(data, new)
            # every tenth episode is kept out of the fit, to tell learning from memorising
            val = data["episode"] % 10 == 9
            fit_obs = {k: v[~val] for k, v in data["obs"].items()}
            val_obs = {k: v[val] for k, v in data["obs"].items()}
            targets = teacher_targets(data["scores"], data["kinds"], a.tau)
            loss = fit(model.policy, fit_obs, targets[~val], a.epochs, a.learning_rate, rng)
            chosen = data["kinds"][val] == "chosen"
            val_scores, val_kinds = data["scores"][val], data["kinds"][val]
            held: dict = {}
            if chosen.any():  # on the chosen states of the held-out tenth
                val_ce = soft_cross_entropy(model.policy, val_obs, targets[val])[chosen]
                unused = (val_obs["sides_used"][chosen] < 0.5).sum(axis=1)
                held = {
                    "val_cross_entropy": float(val_ce.mean()),  # the student's
                    "val_target_entropy": float(entropy(targets[val][chosen]).mean()),  # the least possible
                    "val_uniform": float(np.log(unused).mean()),  # a uniform choice's
                }
                picks = agreement(model.policy, val_obs, val_scores, val_kinds)
                held |= {f"val_{k}": v for k, v in picks.items()}
            model.save(str(out))
            save_data(out.with_suffix(".data.npz"), data)
            meta["wall_seconds"] = round(time.perf_counter() - t0, 1)
            out.with_suffix(".json").write_text(json.dumps(meta, indent=2))
            ev = evaluate(str(out), kw["reward"], a.touches, a.eval_episodes, 2_000_000)
            row = {
                "round": r,
                "acting": acting if r == 0 else "student",
                "states": int(len(data["kinds"])),
                "acting_top1": float(new["correct"].mean()),
                "fit_loss": loss,
                **held,
                "eval_top1": ev["mean"]["top1"],
                "eval_return": ev["mean"]["return"],
                "wall_seconds": round(time.perf_counter() - t0, 1),
            }
            meta["imitated"]["rounds"].append(row)
            meta["wall_seconds"] = row["wall_seconds"]
            out.with_suffix(".json").write_text(json.dumps(meta, indent=2))
            print(json.dumps(row), flush=True)
    print(f"saved {out} ({meta['wall_seconds']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
