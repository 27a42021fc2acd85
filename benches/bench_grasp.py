"""Grasp benchmarks behind docs/PERFORMANCE.md.

1. Detection time (Alg. 2, 128 interest points) on 16,384 points sampled on the mug (no peer
   implementation is timed beside it yet).
2. Grasp trials per second (one thread) on the best full-model grasps of the mug.
3. Success of the top-ranked full-model grasp on every installed YCB object (a table): each object
   at a seeded random pose, 16,384 model points, centre of mass known (``fistd.grasp.ycb_table``,
   also ``fistd grasp-table``).

Run: ``python benches/bench_grasp.py [--objects N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fistd import grasp as fg
from fistd import objects


def bench_detect(repeats: int) -> None:
    mesh = objects.load("025_mug")
    pose = np.array([0, 0, 0, 0, 0, 0, 1.0])
    p, n = fg.model_cloud(mesh, pose, 16384, 0)
    fg.detect(p, n)  # warm up the thread pool
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        grasps = fg.detect(p, n)
        times.append(time.perf_counter() - t)
    print(
        f"detect: 16,384 points, 128 interest points: median {1e3 * np.median(times):.1f} ms, "
        f"min {1e3 * min(times):.1f} ms over {repeats} runs; {len(grasps)} grasps"
    )
    return grasps


def bench_trials(grasps: list, count: int) -> None:
    mesh = objects.load("025_mug")
    pose = [0, 0, 0, 0, 0, 0, 1.0]
    chosen = (grasps * count)[:count]
    fg.trial(mesh, pose, chosen[0])  # the convex decomposition is computed once and cached
    t = time.perf_counter()
    wins = sum(fg.trial(mesh, pose, g).success for g in chosen)
    dt = time.perf_counter() - t
    print(f"trials: {count / dt:.1f} trials/s on one thread ({wins}/{count} held)")


def bench_ycb(limit: int | None, seed: int) -> None:
    print()
    print(fg.format_ycb_table(fg.ycb_table(limit, seed)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=None, help="only the first N YCB objects")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    grasps = bench_detect(args.repeats)
    bench_trials(grasps, args.trials)
    bench_ycb(args.objects, args.seed)


if __name__ == "__main__":
    main()
