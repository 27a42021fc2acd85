"""Recognition timings and accuracy, side by side with peers (docs/PERFORMANCE.md, docs/recognition.md):

1. ``inference``: Triangle-Net on one 512-point cloud, Rust (fistd._core.TriangleNet) vs the PyTorch
   model on the same descriptors (outputs compared too);
2. ``incremental``: one touch adding 1-10 contacts to an episode's cloud, IncrementalClassifier
   (only the new points' triplets) vs rerunning the whole network on all points, and the incremental
   result against the from-scratch network on the same triplets;
3. ``registration``: every observation of the shipped tactile test set is classified and its top-5
   candidates registered (the Recognizer's path): time per top-5 call, how often the lowest loss is
   the true object, and the loss-threshold calibration (docs/recognition.md);
4. ``lookahead``: what ``fistd.lookahead.Lookahead`` asks per chosen poke, the verdict after each of
   960 candidate contacts (5 hypotheses × 192 lines) on a 12-contact cloud:
   ``IncrementalClassifier.probabilities_if_added`` (both threads) vs classifying each candidate
   cloud from scratch with the same Rust network, one call each (the first prototype's path);
5. ``open3d``: Open3D's point-to-point ICP with scaling (open3d.pipelines.registration) on the same
   (cloud, candidate) pairs from the same starts, on the same model points, best start by the same
   Eq. 1 loss; time ratio and accuracy.

Run: nice -n 10 python benches/bench_recognition.py
     [--only inference incremental lookahead registration open3d] [--params '{"coarse_iterations": 4}']
     [--set-seeds 1 2 3] [--calibration-seeds 1 2 3] [--o3d-obs 10]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def timeit(f, reps: int) -> float:
    f()
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps


def bench_inference(threads: int) -> None:
    import torch
    from fistd import _core
    from fistd import objects as library
    from fistd.recognition import DEFAULT_WEIGHTS, SUPPORT_SET
    from fistd.recognition.models import TriangleNet, export_triangle_net

    mug = library.load("025_mug")
    p, n = _core.augment_samples(mug, 1, 1)
    p64, n64 = p[0].astype(np.float64), n[0].astype(np.float64)
    for label, size in (("shipped-size", None), ("paper-size", ((64, 128, 1024), (512, 256), 8))):
        if size is None:
            net = _core.TriangleNet(str(DEFAULT_WEIGHTS))
            tm = None
            tpp = net.triplets_per_point
        else:
            mlp, head, tpp = size
            tm = TriangleNet(24, mlp, head).eval()
            path = "/tmp/bench_tn.safetensors"
            export_triangle_net(tm, list(SUPPORT_SET), path, tpp, False)
            net = _core.TriangleNet(path)
        d, _ = _core.triangle_descriptors(p64, n64, tpp, False, 0)
        rust = timeit(lambda net=net, d=d: net.logits_from_descriptors(d), 5)
        line = f"inference {label} ({len(d)} triplets): Rust {1000 * rust:.2f} ms"
        if tm is not None:
            x = torch.from_numpy(d)[None]
            with torch.no_grad():
                py = timeit(lambda tm=tm, x=x: tm(x), 5)
                diff = np.abs(tm(x)[0].numpy() - net.logits_from_descriptors(d)).max()
            line += f", PyTorch ({threads} thread) {1000 * py:.2f} ms, ratio {py / rust:.2f}"
            line += f", max |diff| {diff:.1e}"
        print(line, flush=True)


def bench_incremental() -> None:
    """Per-touch cost: the env adds a touch's contacts to a cloud of `base` points."""
    from fistd import _core
    from fistd.recognition import DEFAULT_WEIGHTS, SUPPORT_SET
    from fistd.recognition.models import TriangleNet, export_triangle_net

    obs = _load_test_set()
    o = max(obs, key=lambda o: len(o["points"]))
    pts, nrm = o["points"], o["normals"]

    path = "/tmp/bench_tn_paper.safetensors"
    export_triangle_net(
        TriangleNet(24, (64, 128, 1024), (512, 256)).eval(), list(SUPPORT_SET), path, 8, False
    )
    nets = [("shipped", _core.TriangleNet(str(DEFAULT_WEIGHTS)), (64, 256, len(pts) - 10))]
    nets.append(("paper-size", _core.TriangleNet(path), (len(pts) - 10,)))
    for label, net, bases in nets:
        _bench_touches(label, net, pts, nrm, bases)
    net = nets[0][1]
    _check_incremental(net, pts, nrm)


def _bench_touches(label: str, net, pts: np.ndarray, nrm: np.ndarray, bases) -> None:
    from fistd import _core

    for base in bases:
        for k in (1, 4, 10):
            reps = 200 if label == "shipped" else 30
            ts = []
            for r in range(reps):
                inc = _core.IncrementalClassifier(net, r)
                inc.add(pts[:base], nrm[:base])
                t0 = time.perf_counter()
                inc.add(pts[base : base + k], nrm[base : base + k])
                inc.probabilities()
                ts.append(time.perf_counter() - t0)
            full = timeit(lambda b=base, k=k: net.classify(pts[: b + k], nrm[: b + k], 0), 20)
            t = float(np.median(ts))
            print(
                f"incremental touch, {label} net: {k:2d} new contacts on {base:3d}: {1000 * t:.3f} ms "
                f"(median of {reps}); "
                f"full rerun on {base + k} points {1000 * full:.2f} ms; ratio {full / t:.0f}",
                flush=True,
            )


def _check_incremental(net, pts: np.ndarray, nrm: np.ndarray) -> None:
    """The incremental result equals the network run from scratch on the same points and triplets."""
    from fistd import _core

    inc = _core.IncrementalClassifier(net, 5)
    for s in range(0, len(pts), 7):
        inc.add(pts[s : s + 7], nrm[s : s + 7])
    d = _core.triplet_descriptors(pts, nrm, inc.triplets(), net.scale_invariant)
    lg = net.logits_from_descriptors(d)
    e = np.exp(lg - lg.max())
    print(
        f"incremental ({len(pts)} points in touches of 7) vs from scratch on the same triplets: "
        f"max |diff| {np.abs(inc.probabilities() - e / e.sum()).max():.1e}",
        flush=True,
    )


def bench_lookahead() -> None:
    """Per chosen poke of the lookahead policy: 960 candidate verdicts on a 12-contact cloud."""
    from fistd import _core
    from fistd.recognition import DEFAULT_WEIGHTS

    net = _core.TriangleNet(str(DEFAULT_WEIGHTS))
    o = _load_test_set()[0]
    pts, nrm = o["points"][:12].astype(np.float64), o["normals"][:12].astype(np.float64)
    rng = np.random.default_rng(0)
    cand = pts[rng.integers(len(pts), size=960)] + rng.normal(scale=0.01, size=(960, 3))
    cand_n = nrm[rng.integers(len(pts), size=960)]
    state = _core.IncrementalClassifier(net, 0)
    state.add(pts, nrm)
    batched = timeit(lambda: state.probabilities_if_added(cand, cand_n), 20)

    def scratch():
        for p, n in zip(cand, cand_n, strict=True):
            net.classify(np.vstack([pts, p]), np.vstack([nrm, n]), 0)

    loop = timeit(scratch, 3)
    print(
        f"lookahead, 960 candidate contacts on {len(pts)}: probabilities_if_added {1000 * batched:.1f} ms; "
        f"classify from scratch per candidate {1000 * loop:.1f} ms; ratio {loop / batched:.1f}",
        flush=True,
    )


def _load_test_set():
    from fistd.recognition import testset

    return testset.load(testset.DEFAULT_PATH)


def _eq1(tree, pts: np.ndarray, m: np.ndarray) -> float:
    """Eq. 1 in the tactile frame for the 4x4 similarity `m` (tactile -> model)."""
    s = float(np.cbrt(np.linalg.det(m[:3, :3])))
    d, _ = tree.query(pts @ m[:3, :3].T + m[:3, 3])
    return float(np.mean(d**2) / s**2)


def calibrate(losses: np.ndarray, correct: np.ndarray) -> tuple[float, float]:
    """The threshold (geometric midpoint between neighbouring sorted losses) that best separates
    right picks (loss below) from wrong ones, and its accuracy."""
    order = np.sort(losses)
    cands = np.concatenate([[order[0] / 2], np.sqrt(order[:-1] * order[1:]), [order[-1] * 2]])
    acc = [np.mean((losses < c) == correct) for c in cands]
    i = int(np.argmax(acc))
    return float(cands[i]), float(acc[i])


def _register_all(rec, targets, obs: list[dict]) -> list[dict]:
    """The Recognizer's path on every observation: classify, register the top-5, pick the lowest."""
    rows = []
    for i, o in enumerate(obs):
        prob = rec.classify(o["points"], o["normals"])
        top5 = [int(j) for j in np.argsort(-prob)[:5]]
        t0, c0 = time.perf_counter(), time.process_time()
        regs = targets.register(o["points"], top5)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        b = int(np.argmin([r[2] for r in regs]))
        truth = rec.classes.index(o["id"])
        rows.append(dict(i=i, top5=top5, regs=regs, ms=1000 * dt, cpu=1000 * dc, pick=top5[b], truth=truth))
    return rows


def _best_and_correct(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    best = np.array([min(reg[2] for reg in r["regs"]) for r in rows])
    return best, np.array([r["pick"] == r["truth"] for r in rows])


def _fresh_sets(seeds: list[int]) -> list[dict]:
    """Observations made exactly like the tactile test set, with other seeds."""
    import tempfile
    from pathlib import Path

    from fistd.recognition import SUPPORT_SET, testset

    out = []
    with tempfile.TemporaryDirectory() as td:
        for seed in seeds:
            path = testset.build(list(SUPPORT_SET), Path(td) / f"set{seed}.npz", seed=seed, progress=False)
            out += testset.load(path)
    return out


def bench_registration(
    o3d_obs: int, o3d_iters: int, calibration_seeds: list[int], params: dict, set_seeds: list[int]
) -> None:
    from fistd.recognition import Recognizer
    from scipy.spatial import cKDTree

    obs = _fresh_sets(set_seeds) if set_seeds else _load_test_set()
    name = f"fresh sets {set_seeds}" if set_seeds else "the tactile test set"
    rec = Recognizer.default()
    targets = rec._support()
    if params:
        targets = targets.configure(**{k: tuple(v) if isinstance(v, list) else v for k, v in params.items()})
    print(f"registration parameters: {targets.params}", flush=True)
    t0 = time.perf_counter()
    targets.prepare()
    print(f"support set: {len(rec.classes)} targets prepared in {time.perf_counter() - t0:.2f} s", flush=True)
    rows = _register_all(rec, targets, obs)
    ms = np.array([r["ms"] for r in rows])
    in5 = [r for r in rows if r["truth"] in r["top5"]]
    hit = sum(r["pick"] == r["truth"] for r in in5)
    print(
        f"top-5 registration on {name} ({len(obs)} observations, "
        f"{np.mean([len(o['points']) for o in obs]):.0f} points on average): "
        f"median {np.median(ms):.1f} ms, mean {ms.mean():.1f} ms, max {ms.max():.1f} ms per call; "
        f"CPU time (all threads) median {np.median([r['cpu'] for r in rows]):.1f} ms "
        f"(load average {os.getloadavg()[0]:.1f})",
        flush=True,
    )
    print(
        f"registration picks the true object for {hit}/{len(in5)} observations whose true object is "
        f"in the top-5 ({100 * hit / max(len(in5), 1):.1f} %)",
        flush=True,
    )
    for r in in5:
        if r["pick"] != r["truth"]:
            losses = {rec.classes[j]: f"{reg[2]:.2e}" for j, reg in zip(r["top5"], r["regs"], strict=True)}
            print(f"  miss: obs {r['i']} {rec.classes[r['truth']]} -> {rec.classes[r['pick']]} {losses}")
    # Loss threshold: a recognition counts as a success when the lowest loss is below it; the
    # right decision is "success" exactly when the pick is the true object. Calibrated on fresh
    # tactile observations (the test set's patterns with other seeds), checked on the test set.
    rms = lambda x: 1000 * np.sqrt(x)  # noqa: E731
    best, correct = _best_and_correct(rows)
    if calibration_seeds:
        cal = _fresh_sets(calibration_seeds)
        cb, cc = _best_and_correct(_register_all(rec, targets, cal))
        thr, acc = calibrate(cb, cc)
        print(
            f"calibration set (seeds {calibration_seeds}, {len(cal)} observations, {100 * cc.mean():.1f} % "
            f"right picks): right picks' lowest loss median {np.median(cb[cc]):.2e} m^2, wrong picks' "
            f"median {np.median(cb[~cc]):.2e}; threshold {thr:.2e} m^2 (RMS {rms(thr):.2f} mm) decides "
            f"right for {100 * acc:.1f} %",
            flush=True,
        )
    else:
        thr = rec.loss_threshold
    ok = best < thr
    print(
        f"{name} with threshold {thr:.2e} m^2: success decision right for "
        f"{100 * np.mean(ok == correct):.1f} % of {len(rows)} observations "
        f"(always 'success': {100 * correct.mean():.1f} %); precision "
        f"{100 * np.mean(correct[ok]):.1f} %, recall {100 * np.mean(ok[correct]):.1f} %",
        flush=True,
    )
    if o3d_obs == 0:
        return
    import open3d as o3d

    reg = o3d.pipelines.registration
    est = reg.TransformationEstimationPointToPoint(with_scaling=True)
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-9, relative_rmse=1e-4, max_iteration=o3d_iters)
    trees: dict[int, object] = {}
    clouds: dict[int, object] = {}
    t_ours = t_o3d = 0.0
    hit_o = hit_f = tot = 0
    for r in in5[:o3d_obs]:
        o = obs[r["i"]]
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(o["points"]))
        t0 = time.perf_counter()
        targets.register(o["points"], r["top5"])
        t_ours += time.perf_counter() - t0
        losses = []
        for j in r["top5"]:
            if j not in clouds:
                mp = targets.points(j)
                clouds[j] = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(mp))
                trees[j] = cKDTree(mp)
            starts = targets.starts(o["points"], j)
            dist = 2.0 * float(np.ptp(targets.points(j), axis=0).max())  # every pair is a correspondence
            t0 = time.perf_counter()
            res = [reg.registration_icp(src, clouds[j], dist, s, est, crit) for s in starts]
            t_o3d += time.perf_counter() - t0
            losses.append(min(_eq1(trees[j], o["points"], np.asarray(x.transformation)) for x in res))
        tot += 1
        hit_o += r["top5"][int(np.argmin(losses))] == r["truth"]
        hit_f += r["pick"] == r["truth"]
    print(
        f"Open3D ICP (point-to-point, with scaling, <= {o3d_iters} iterations) from the same "
        f"{len(starts)} starts on the same {tot} x 5 pairs: {1000 * t_o3d / tot:.0f} ms per top-5 call vs "
        f"fistd {1000 * t_ours / tot:.1f} ms (fistd {t_o3d / t_ours:.0f}x faster); right object "
        f"{hit_o}/{tot} (Open3D) vs {hit_f}/{tot} (fistd)",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--only", nargs="+", default=["inference", "incremental", "lookahead", "registration", "open3d"]
    )
    ap.add_argument("--o3d-obs", type=int, default=1000, help="observations for the Open3D comparison")
    ap.add_argument("--o3d-iters", type=int, default=30)
    ap.add_argument("--params", type=json.loads, default={}, help="registration parameters (JSON)")
    ap.add_argument(
        "--set-seeds", type=int, nargs="*", default=[], help="measure on fresh sets, not the test set"
    )
    ap.add_argument(
        "--calibration-seeds", type=int, nargs="*", default=[1, 2, 3], help="seeds of the calibration sets"
    )
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    if "inference" in a.only:
        bench_inference(a.threads)
    if "incremental" in a.only:
        bench_incremental()
    if "lookahead" in a.only:
        bench_lookahead()
    if "registration" in a.only or "open3d" in a.only:
        bench_registration(
            a.o3d_obs if "open3d" in a.only else 0, a.o3d_iters, a.calibration_seeds, a.params, a.set_seeds
        )


if __name__ == "__main__":
    main()
