"""``fistd recognition-curve``: how well the env's classifier recognises the object after 8 … 256
touches, for the scripted sampling patterns, on episode seeds disjoint from training's.

For every policy, budget and support-set object, ``--episodes`` env episodes
(``reward="recognition"``, the env's incremental classifier) give top-1, top-5 and the mean
probability of the true object at the episode's end; ``--register`` adds the full recogniser
(classifier top 5 + scaled registration, Section III-A) on the same final clouds. Prints the
Markdown table, writes a PNG plot (``--plot``), and ``--json`` prints the rows.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fistd.recognition.recognizer import DEFAULT_WEIGHTS, SUPPORT_SET
from fistd.text import plain

BUDGETS = (8, 16, 32, 64, 128, 256)
POLICIES = ("spread", "random", "strokes")
SEED0 = 5_000_000  # evaluation episode seeds start here; training never uses gym seeds


@dataclass
class CurveRow:
    policy: str
    touches: int
    episodes: int
    top1: float
    top5: float
    confidence: float
    contacts: float
    #: The full recogniser's pick (lowest Eq. 1 loss among the top 5) is the true object.
    registered_top1: float | None = None
    #: ... and its loss is below the calibrated threshold (it would be accepted).
    registered_accepted: float | None = None
    #: Median wall time of one top-5 registration, ms.
    register_ms: float | None = None
    #: Expected calibration error of the top-1 probability over these episodes (15 bins).
    ece: float | None = None
    #: Per episode: (top-1 probability, whether top-1 is right), for pooled calibration errors.
    top1_pairs: list = None  # type: ignore[assignment]


def run_episode(env, policy, object_id: str, seed: int):
    """One episode to the end of its budget; returns the final info and the tactile cloud."""
    from fistd.policies import step_policy

    obs, info = env.reset(seed=seed, options={"object_id": object_id})
    policy.reset()
    done = False
    while not done:
        obs, _, term, trunc, info = step_policy(env, policy, obs)
        done = term or trunc
    return info, env.unwrapped.tactile_cloud()


def curve(
    weights: Path = DEFAULT_WEIGHTS,
    policies: Sequence[str] = POLICIES,
    budgets: Sequence[int] = BUDGETS,
    episodes: int = 3,
    ids: Sequence[str] = SUPPORT_SET,
    register: bool = False,
    seed0: int = SEED0,
    progress: bool = True,
) -> list[CurveRow]:
    import gymnasium as gym

    import fistd  # noqa: F401
    from fistd.policies import make_policy

    recognizer = None
    if register:
        from fistd.recognition.recognizer import Recognizer

        recognizer = Recognizer(weights)
    jobs = [(p, b) for p in policies for b in budgets]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs) * len(ids) * episodes, desc="recognition curve", unit="episode")
    rows = []
    try:
        for pol_name, budget in jobs:
            mode = "move" if pol_name == "strokes" else "poke"
            env = gym.make(
                "fistd/TactileExplore-v0",
                objects=list(ids),
                action_mode=mode,
                reward="recognition",
                classifier_weights=str(weights),
                max_touches=budget,
                observe_variance=pol_name == "max-variance",
            )
            t1, t5, conf, nc, rt1, racc, rms, pairs = [], [], [], [], [], [], [], []
            for e in range(episodes):
                for j, oid in enumerate(ids):
                    seed = seed0 + 1000 * e + j
                    info, cloud = run_episode(env, make_policy(pol_name, budget, seed=seed), oid, seed)
                    t1.append(info["correct"])
                    t5.append(info["in_top5"])
                    pairs.append((float(info["top5"][0][1]), bool(info["correct"])))
                    conf.append(info["confidence"])
                    nc.append(info["n_contacts"])
                    if recognizer is not None:
                        try:
                            t = time.perf_counter()
                            rec = recognizer.recognize(cloud["points"], cloud["normals"], seed=seed)
                            rms.append(1e3 * (time.perf_counter() - t))
                            rt1.append(rec.object_id == oid)
                            racc.append(rec.object_id == oid and rec.success)
                        except ValueError:  # too few or too close contacts to register
                            rt1.append(False)
                            racc.append(False)
                    if bar is not None:
                        bar.update(1)
            env.close()
            rows.append(
                CurveRow(
                    pol_name,
                    budget,
                    len(t1),
                    float(np.mean(t1)),
                    float(np.mean(t5)),
                    float(np.mean(conf)),
                    float(np.mean(nc)),
                    float(np.mean(rt1)) if rt1 else None,
                    float(np.mean(racc)) if racc else None,
                    float(np.median(rms)) if rms else None,
                    calibration_error(pairs),
                    pairs,
                )
            )
    except KeyboardInterrupt:
        print("interrupted: reporting the rows finished so far")
    finally:
        if bar is not None:
            bar.close()
    return rows


def calibration_error(pairs, bins: int = 15) -> float:
    """ECE of the top-1 probability: Σ_b |accuracy_b − confidence_b| · n_b / n, equal-width bins."""
    conf = np.array([p for p, _ in pairs])
    right = np.array([r for _, r in pairs], dtype=float)
    edges = np.linspace(0.0, 1.0, bins + 1)
    ece = 0.0
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (conf > lo) & (conf <= hi)
        if m.any():
            ece += abs(right[m].mean() - conf[m].mean()) * m.mean()
    return float(ece)


def markdown(rows: list[CurveRow]) -> str:
    reg = any(r.registered_top1 is not None for r in rows)
    head = "| policy | touches | episodes | contacts | top-1 | top-5 | mean p(true) |"
    sep = "|---|---|---|---|---|---|---|"
    if reg:
        head += " recogniser top-1 | accepted and right | top-5 registration (median ms) |"
        sep += "---|---|---|"
    lines = [head, sep]
    for r in rows:
        line = (
            f"| {r.policy} | {r.touches} | {r.episodes} | {r.contacts:.1f} | {100 * r.top1:.1f} % | "
            f"{100 * r.top5:.1f} % | {r.confidence:.3f} |"
        )
        if reg:
            if r.registered_top1 is not None:
                ms = f"{r.register_ms:.0f}" if r.register_ms is not None else ""
                line += f" {100 * r.registered_top1:.1f} % | {100 * r.registered_accepted:.1f} % | {ms} |"
            else:
                line += " | | |"
        lines.append(line)
    return "\n".join(lines)


def plot(rows: list[CurveRow], path: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for pol in dict.fromkeys(r.policy for r in rows):
        rs = [r for r in rows if r.policy == pol]
        x = [r.touches for r in rs]
        axes[0].plot(x, [100 * r.top1 for r in rs], "o-", label=pol)
        axes[1].plot(x, [100 * r.top5 for r in rs], "o-", label=pol)
        axes[2].plot(x, [r.confidence for r in rs], "o-", label=pol)
        if rs[0].registered_top1 is not None:
            axes[0].plot(x, [100 * r.registered_top1 for r in rs], "s--", label=f"{pol} + registration")
    for ax, name in zip(axes, ["top-1 (%)", "top-5 (%)", "mean p(true object)"], strict=True):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("touches")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fistd recognition-curve``."""
    ap = argparse.ArgumentParser(
        prog="fistd recognition-curve",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--weights", type=Path, default=DEFAULT_WEIGHTS, help="Triangle-Net weights (default: shipped)"
    )
    ap.add_argument(
        "--policies", nargs="+", default=list(POLICIES), help="spread, random, strokes, one-side, ..."
    )
    ap.add_argument("--budgets", nargs="+", type=int, default=list(BUDGETS), help="touch budgets")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per object and budget (default 3)")
    ap.add_argument("--register", action="store_true", help="also the full recogniser (top 5 + registration)")
    ap.add_argument("--plot", type=Path, default=None, help="write a PNG plot here")
    ap.add_argument("--json", action="store_true", help="print the rows as one JSON list last")
    a = ap.parse_args(argv)
    if a.episodes < 1 or any(b < 1 for b in a.budgets):
        ap.error("--episodes and --budgets must be positive")
    rows = curve(a.weights, a.policies, a.budgets, a.episodes, register=a.register)
    print(markdown(rows))
    pooled = [p for r in rows for p in r.top1_pairs]
    if pooled:
        print(
            f"expected calibration error of the top-1 probability over all {len(pooled)} episodes: "
            f"{calibration_error(pooled):.3f}"
        )
    if a.plot is not None:
        plot(rows, a.plot, f"{a.weights.name}")
        print(f"wrote {a.plot}")
    if a.json:
        print(json.dumps([{k: v for k, v in asdict(r).items() if k != "top1_pairs"} for r in rows]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
