"""The env's ``reward="grasp"`` with ``grasp_source="model"`` (the framework of Fig. 2) over the
support set and a spread of novel objects: how often the contacts are recognised (and as what),
how often the planned grasp holds, and what the last step costs. Beside it, the same episodes
with ``grasp_source="ugpis"`` (the model-free path alone).

One episode per object and seed: ``--pokes`` spread pokes (``fistd.policies.SpreadPokes``), the
variance observation off. Run: ``python benches/bench_env_framework.py [--pokes 96] [--seeds 1]``.
"""

import argparse
import time

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
from fistd.policies import SpreadPokes
from fistd.recognition import SUPPORT_SET
from fistd.table3 import novel_objects


def episode(env, pokes: int, seed: int) -> tuple[dict, float]:
    """The last step's ``grasp_attempt`` and its wall time (s)."""
    policy = SpreadPokes(pokes, seed=seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(pokes - 1):
        obs, *_ = env.step(policy(obs))
    t = time.perf_counter()
    _, _, _, _, info = env.step(policy(obs))
    return info["grasp_attempt"], time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pokes", type=int, default=96)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--novel", type=int, default=10)
    args = ap.parse_args()
    groups = {"support set": list(SUPPORT_SET), "novel": novel_objects(args.novel)}
    print(f"{args.pokes} spread pokes per episode, {args.seeds} episode(s) per object\n")
    cols = [
        "objects",
        "episodes",
        "recognised right",
        "recognised wrong",
        "not recognised (uGPIS)",
        "held, model source",
        "held, uGPIS source",
        "last step, model (median s)",
        "last step, uGPIS (median s)",
    ]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for name, ids in groups.items():
        right = wrong = none = held_m = held_u = eps = 0
        t_m, t_u = [], []
        for oid in ids:
            envs = {
                src: gym.make(
                    "fistd/TactileExplore-v0",
                    object_id=oid,
                    reward="grasp",
                    grasp_source=src,
                    observe_variance=False,
                    max_touches=args.pokes,
                ).unwrapped
                for src in ("model", "ugpis")
            }
            for seed in range(args.seeds):
                a, t = episode(envs["model"], args.pokes, seed)
                eps += 1
                t_m.append(t)
                held_m += a["success"]
                if a["recognised"] is None:
                    none += 1
                elif a["recognised"] == oid:
                    right += 1
                else:
                    wrong += 1
                    print(f"  {oid} (seed {seed}) recognised as {a['recognised']}")
                a, t = episode(envs["ugpis"], args.pokes, seed)
                t_u.append(t)
                held_u += a["success"]
        print(
            f"| {name} | {eps} | {right} | {wrong} | {none} | {held_m} ({100 * held_m / eps:.1f} %) | "
            f"{held_u} ({100 * held_u / eps:.1f} %) | {np.median(t_m):.2f} | {np.median(t_u):.2f} |"
        )


if __name__ == "__main__":
    main()
