"""Recognition timings, side by side with peers (docs/PERFORMANCE.md):

1. Triangle-Net on one 512-point cloud: Rust inference (fistd._core.TriangleNet) vs the PyTorch
   model on the same descriptors (outputs compared too);
2. the incremental classifier: cost of one touch adding `--touch-points` contacts;
3. registration of one tactile cloud with 5 candidates: fistd (48 restarts each) vs trimesh's ICP
   (`trimesh.registration.icp`, scale on) from the same 48 starts.

Run: nice -n 10 python benches/bench_recognition.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def timeit(f, reps: int) -> float:
    f()
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--touch-points", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    from fistd import _core
    from fistd import objects as library
    from fistd.recognition import DEFAULT_WEIGHTS, SUPPORT_SET
    from fistd.recognition.models import TriangleNet, export_triangle_net

    mug = library.load("025_mug")
    p, n = _core.augment_samples(mug, 1, 1)
    p64, n64 = p[0].astype(np.float64), n[0].astype(np.float64)
    for label, size in (("shipped-size", None), ("paper-size", ((64, 128, 1024), (512, 256), 8))):
        if size is None:
            if not DEFAULT_WEIGHTS.is_file():
                continue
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
        line = f"{label} ({len(d)} triplets): Rust {1000 * rust:.2f} ms"
        if tm is not None:
            x = torch.from_numpy(d)[None]
            with torch.no_grad():
                py = timeit(lambda tm=tm, x=x: tm(x), 5)
                diff = np.abs(tm(x)[0].numpy() - net.logits_from_descriptors(d)).max()
            line += f", PyTorch ({a.threads} thread) {1000 * py:.2f} ms, ratio {py / rust:.2f}"
            line += f", max |diff| {diff:.1e}"
        print(line)
        inc = net.incremental(0)
        inc.add(p64[:256], n64[:256])
        k = a.touch_points
        state = {"i": 256}

        def touch(inc=inc, state=state, k=k):
            i = state["i"] % 500
            inc.add(p64[i : i + k], n64[i : i + k])
            inc.probabilities()
            state["i"] += k

        print(f"  incremental touch adding {k} contacts: {1000 * timeit(touch, 50):.3f} ms")

    # Registration: 5 candidates, a partial cloud of the first.
    import trimesh

    ids = ["035_power_drill", "025_mug", "011_banana", "048_hammer", "006_mustard_bottle"]
    meshes = [library.load(i) for i in ids]
    targets = _core.RegistrationTargets(meshes)
    c, _ = _core.augment_samples(meshes[0], 1, 3, n_points=256)
    src = c[0].astype(np.float64)
    ours = timeit(lambda: targets.register(src, list(range(5))), 3)
    regs = targets.register(src, list(range(5)))
    print(
        f"fistd top-5 registration ({len(src)} points): {1000 * ours:.1f} ms; losses",
        [f"{r[2]:.2e}" for r in regs],
    )
    tms = [trimesh.Trimesh(m.vertices, m.faces) for m in meshes]
    rots = [np.eye(3)] + [
        trimesh.transformations.random_rotation_matrix(np.random.default_rng(s).random(3))[:3, :3]
        for s in range(47)
    ]
    t0 = time.perf_counter()
    best = []
    for tmesh in tms:
        b = np.inf
        for r in rots:
            init = np.eye(4)
            init[:3, :3] = r
            init[:3, 3] = tmesh.centroid - r @ src.mean(axis=0)
            _, _, cost = trimesh.registration.icp(
                src, tmesh, initial=init, threshold=1e-6, max_iterations=15, scale=True
            )
            b = min(b, cost)
        best.append(b)
    peer = time.perf_counter() - t0
    print(
        f"trimesh ICP, same 48 starts x 5 candidates: {1000 * peer:.0f} ms (ratio {peer / ours:.1f}); costs",
        [f"{x:.2e}" for x in best],
    )


if __name__ == "__main__":
    main()
