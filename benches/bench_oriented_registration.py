"""Registration on contacts and normals against Section III-A's on points alone, and against a
NumPy/SciPy implementation of the same point-and-normal ICP (docs/PERFORMANCE.md,
docs/recognition.md).

For ``--states`` env states (``--pokes`` spread pokes on the support set's objects in turn, seeds
``--seed`` on; the thin and long objects first, where the poses are hardest), the true model is
registered three ways on the contacts:

- ``points``: ``RegistrationTargets.register`` (scaled ICP on the points, Section III-A);
- ``oriented``: ``RegistrationTargets.register_oriented`` (rigid ICP on points and normals);
- ``oriented-grid``: the same with ``oriented_grid=True`` (the pruning stages read a binned grid);
- ``scipy``: the same schedule as ``oriented`` from the same starts
  (``RegistrationTargets.starts``) on the same target points and normals
  (``RegistrationTargets.oriented_points``), written with ``scipy.spatial.cKDTree`` (6-D
  queries) and NumPy's SVD: a peer for the time, and a check that the Rust answer (exact
  look-ups) is the algorithm's.

Per way: the time per registration (one thread: ``RAYON_NUM_THREADS=1`` is set before the import),
how often the cloud lands within 5 mm (mean) of where the true pose puts it, and the median of
that mean distance. Each ``--search KEY=VALUE[,KEY=VALUE]`` adds a row: ``oriented`` with those
registration parameters changed (``RegistrationTargets.configure``: ``restarts=32``,
``translations=6,restarts=64``, …), the size of the search against what it finds.

Run: python benches/bench_oriented_registration.py [--states 48] [--pokes 12] [--seed 9000000]
    [--search restarts=32 restarts=128 ...]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("RAYON_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def kabsch(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The rigid 4×4 map minimising ``Σ |R p + t - q|²``."""
    pc, qc = p.mean(0), q.mean(0)
    u, _, vt = np.linalg.svd((q - qc).T @ (p - pc))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, qc - r @ pc
    return m


def scipy_icp(pts, nrm, mp, mn, tree, w, m, iters):
    """Point-and-normal ICP as ``src/recognition/oriented_registration.rs`` runs it."""
    src = np.vstack([pts, pts + w * nrm])
    last = np.inf
    for _ in range(iters):
        d, j = tree.query(np.hstack([pts @ m[:3, :3].T + m[:3, 3], w * nrm @ m[:3, :3].T]))
        loss = float(np.mean(d**2))
        converged = np.isfinite(last) and last - loss <= 1e-4 * last
        last = loss
        if converged:
            break
        m = kabsch(src, np.vstack([mp[j], mp[j] + w * mn[j]]))
    return m, last


def scipy_register(pts, nrm, starts, mp, mn, tree, w, params):
    """The Rust schedule (``register_oriented``): prune, prune, refine; the lowest loss."""

    def stride(k):
        n = min(len(pts), k)
        idx = [i * len(pts) // n for i in range(n)]
        return pts[idx], nrm[idx]

    def prune(ms, k, iters, keep):
        p, n = stride(k)
        scored = sorted((scipy_icp(p, n, mp, mn, tree, w, m, iters) for m in ms), key=lambda x: x[1])
        return [m for m, _ in scored[:keep]]

    it = params["coarse_iterations"]
    ms = prune(list(starts), params["coarse_points"], it, params["keep"])
    ms = prune(ms, 2 * params["coarse_points"], 2 * it, params["refine"])
    p, n = stride(params["refine_points"])
    fine = [scipy_icp(p, n, mp, mn, tree, w, m, params["refine_iterations"])[0] for m in ms]
    losses = [tree.query(np.hstack([pts @ m[:3, :3].T + m[:3, 3], w * nrm @ m[:3, :3].T]))[0] for m in fine]
    return fine[int(np.argmin([np.mean(d**2) for d in losses]))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=48)
    ap.add_argument("--pokes", type=int, default=12)
    ap.add_argument("--seed", type=int, default=9_000_000)
    ap.add_argument(
        "--search",
        nargs="*",
        default=[],
        metavar="KEY=VALUE[,KEY=VALUE]",
        help="extra rows: the oriented registration with these RegistrationTargets.configure "
        "parameters (integers), e.g. restarts=32 or restarts=64,translations=6",
    )
    a = ap.parse_args()
    searches = {}
    for spec in a.search:
        try:
            searches[f"oriented {spec}"] = {k: int(v) for k, v in (kv.split("=") for kv in spec.split(","))}
        except ValueError:
            ap.error(f"--search takes KEY=VALUE[,KEY=VALUE] with integer values, got {spec!r}")

    import fistd  # noqa: F401
    import gymnasium as gym
    from fistd.policies import SpreadPokes
    from fistd.recognition import Recognizer
    from fistd.recognition.recognizer import SUPPORT_SET, THIN_OBJECTS
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    rec = Recognizer()
    targets = rec._support()
    params, w = targets.params, targets.normal_weight
    objects = list(THIN_OBJECTS) + [o for o in SUPPORT_SET if o not in THIN_OBJECTS]
    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=a.pokes
    )
    peers = {}
    gridded = targets.configure(oriented_grid=True)
    try:
        searched = {k: targets.configure(**kw) for k, kw in searches.items()}
    except (TypeError, ValueError) as e:
        ap.error(f"--search: {e}")
    times = {"points": [], "oriented": [], "oriented-grid": [], "scipy": []} | {k: [] for k in searched}
    near = {k: 0 for k in times}
    errors = {k: [] for k in times}  # mean distance of the cloud from where the true pose puts it, m
    agree = 0
    for e in range(a.states):
        obj, seed = objects[e % len(objects)], a.seed + e
        env.reset(seed=seed, options={"object_id": obj})
        pol = SpreadPokes(a.pokes, seed=seed)
        info = {}
        for _ in range(a.pokes):
            *_, info = env.step(pol())
        cloud = env.unwrapped.tactile_cloud()
        pts, nrm = cloud["points"].astype(np.float64), cloud["normals"].astype(np.float64)
        if len(pts) < 3:
            continue
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        pose = info["object_pose"]
        r = Rotation.from_quat(pose[3:]).as_matrix()
        at_truth = (pts - pose[:3]) @ r  # world → object frame by the true pose
        cls = rec.classes.index(obj)
        if cls not in peers:
            targets.prepare([cls])  # the grids, built once per model, are not timed
            gridded.prepare([cls], oriented=True)
            mp, mn = targets.oriented_points(cls)
            peers[cls] = (mp, mn, cKDTree(np.hstack([mp, w * mn])))
        mp, mn, tree = peers[cls]
        starts = targets.starts(pts, cls)
        got = {}
        t0 = time.perf_counter()
        got["points"] = np.asarray(targets.register(pts, [cls])[0][0])
        t1 = time.perf_counter()
        got["oriented"] = np.asarray(targets.register_oriented(pts, nrm, [cls], 1)[0][0][0])
        t2 = time.perf_counter()
        got["oriented-grid"] = np.asarray(gridded.register_oriented(pts, nrm, [cls], 1)[0][0][0])
        t3 = time.perf_counter()
        got["scipy"] = scipy_register(pts, nrm, starts, mp, mn, tree, w, params)  # scale-1 starts
        t4 = time.perf_counter()
        ways = ("points", "oriented", "oriented-grid", "scipy")
        for k, dt in zip(ways, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            times[k].append(dt)
        for k, t in searched.items():
            t0 = time.perf_counter()
            got[k] = np.asarray(t.register_oriented(pts, nrm, [cls], 1)[0][0][0])
            times[k].append(time.perf_counter() - t0)
        for k, m in got.items():
            errors[k].append(np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - at_truth, axis=1).mean())
            near[k] += errors[k][-1] < 5e-3
        agree += np.abs(got["oriented"] - got["scipy"]).max() < 1e-6
    env.close()
    n = len(times["points"])
    print(f"{n} states, {a.pokes} spread pokes each, seeds {a.seed:,} on (one thread)")
    print("| registration | median time | within 5 mm of the true pose | median distance |")
    print("|---|---|---|---|")
    for k in times:
        err = 1e3 * np.median(errors[k])
        print(f"| {k} | {1e3 * np.median(times[k]):.1f} ms | {near[k]} of {n} | {err:.1f} mm |")
    ratio = np.median(times["scipy"]) / np.median(times["oriented"])
    print(f"scipy / oriented time: {ratio:.1f}x; the same pose (to 1e-6) in {agree} of {n}")
    grid = np.median(times["oriented"]) / np.median(times["oriented-grid"])
    print(f"oriented / oriented-grid time: {grid:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
