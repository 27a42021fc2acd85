"""One touch's incremental uGPIS update against a full refit at n ~ 2000, with the 16^3 = 4096-point
variance grid the env observes.

The model is fitted with fixed workspace bounds, then touches arrive as the env delivers them:
one contact and `--free` free-space points along the approach, which also remove the grid points
within d. Timed: `add_observations` (factor + variance-grid update) against refitting the same
training set from scratch (factor, then V = L^-1 K(X, Q) for the grid).

Run: env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/bench_ugpis_update.py
[--dtype float32]  (the variance cache's precision; the env uses float32)
"""

import argparse
import time

import numpy as np
from fistd.surface import UGPIS


def touch(rng, r_obj=0.05, r_ws=0.1, n_free=30):
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    c = r_obj * d
    t = np.linspace(r_ws, r_obj + 0.006, n_free)[:, None]
    return c[None, :], t * d[None, :]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--free", type=int, default=30)
    ap.add_argument("--touches", type=int, default=10)
    ap.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    b = ((-0.1, -0.1, -0.1), (0.1, 0.1, 0.1))
    g = (np.arange(16) + 0.5) / 16 * 0.2 - 0.1
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts, free = [], []
    while True:
        c, f = touch(rng, n_free=args.free)
        pts.append(c)
        free.append(f)
        m = UGPIS(np.concatenate(pts), np.concatenate(free), bounds=b)
        if (len(pts) * (1 + args.free)) + 800 >= args.n:
            break
    model = m.fit()
    n0 = len(model.training_set()[1])
    t = time.perf_counter()
    model.set_variance_grid(grid, dtype=args.dtype)
    t_grid = time.perf_counter() - t
    inc, fac, refit = [], [], []
    for _ in range(args.touches):
        c, f = touch(rng, n_free=args.free)
        t = time.perf_counter()
        model.add_observations(c, f)
        _ = model.grid_variance()
        inc.append(time.perf_counter() - t)
    n1 = len(model.training_set()[1])
    # The same work from scratch: refit the final training set, with and without the grid.
    for _ in range(3):
        p = np.concatenate(pts + [model._points[len(np.concatenate(pts)) :]])
        fr = np.concatenate(free + [model._free[len(np.concatenate(free)) :]])
        t = time.perf_counter()
        ref = UGPIS(p, fr, bounds=b).fit()
        fac.append(time.perf_counter() - t)
        ref.set_variance_grid(grid)
        refit.append(time.perf_counter() - t)
    tol = 1e-8 if args.dtype == "float64" else 1e-5
    assert np.allclose(ref.grid_variance(), model.grid_variance(), atol=tol)
    t_inc, t_fac, t_ref = np.median(inc), np.median(fac), np.median(refit)
    print(
        f"training points: {n0} at fit, {n1} after {args.touches} touches "
        f"of 1 contact + {args.free} free points"
    )
    print(f"variance grid attach (V = L^-1 K, m = 4096, {args.dtype}): {1e3 * t_grid:.0f} ms")
    print("| operation | median (ms) |")
    print("|---|---|")
    print(f"| full refit, factor only | {1e3 * t_fac:.1f} |")
    print(f"| full refit + 4096-point variance grid | {1e3 * t_ref:.1f} |")
    print(f"| one touch, incremental (factor + grid) | {1e3 * t_inc:.1f} |")
    print(
        f"touch / (refit + grid) = {100 * t_inc / t_ref:.1f} %; "
        f"touch / factor-only refit = {100 * t_inc / t_fac:.1f} %"
    )


if __name__ == "__main__":
    main()
