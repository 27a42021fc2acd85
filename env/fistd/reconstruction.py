"""The reconstruction table (paper Section IV-C): Chamfer distance from the uGPIS and GPIS surfaces
to the true mesh after scripted tactile pokes.

For every object and poke budget, one episode of ``fistd/TactileExplore-v0`` is run with
``SpreadPokes(n, seed)``; its whole tactile cloud (contacts, normals, free-space probe centres)
is given to uGPIS (one parameter set for all objects: the defaults of :class:`fistd.surface.UGPIS`)
and to GPIS (contacts and normals, ``d_n`` fixed for all objects). Each surface is sampled with
``N_SAMPLES`` area-uniform points and compared with as many points sampled on the true mesh,
placed by ``info["object_pose"]``.

Chamfer distance (mm), symmetric: ``CD(A, B) = 1/2 (mean_a min_b |a - b| + mean_b min_a |a - b|)``
with Euclidean (not squared) distances. A failed reconstruction (no level set found or a
numerical error) is reported as ``fail``.

Run ``python -m fistd.reconstruction`` (or ``fistd reconstruction``); ``--help`` lists options.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

OBJECTS = [
    "025_mug",
    "024_bowl",
    "011_banana",
    "037_scissors",
    "043_phillips_screwdriver",
    "033_spatula",
    "042_adjustable_wrench",
    "050_medium_clamp",
    "051_large_clamp",
    # large and flat: where a lengthscale of 1/10 of the box put surface far from the contacts
    "029_plate",
    "003_cracker_box",
    "036_wood_block",
]
POKES = [16, 32, 64]
N_SAMPLES = 16384
GPIS_D_N = 0.005


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def explore(env: Any, policy: Any, n_pokes: int, seed: int) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Runs ``n_pokes`` actions of ``policy`` from ``env.reset(seed=seed)``; returns the tactile
    cloud (world metres) and the last ``info``."""
    _, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    for _ in range(n_pokes):
        _, _, terminated, truncated, info = env.step(policy(None))
        if terminated:
            break
    return env.unwrapped.tactile_cloud(), info


def sample_mesh(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` area-uniform points on a triangle mesh."""
    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    t = tri[f]
    return (1 - r1)[:, None] * t[:, 0] + (r1 * (1 - r2))[:, None] * t[:, 1] + (r1 * r2)[:, None] * t[:, 2]


def true_surface_points(info: dict[str, Any], n: int = N_SAMPLES, seed: int = 0) -> np.ndarray:
    """Points on the episode's object mesh in world coordinates."""
    from fistd import objects

    mesh = objects.load(info["object_id"])
    pose = np.asarray(info["object_pose"], dtype=np.float64)
    p = sample_mesh(mesh.vertices, mesh.faces, n, seed)
    return p @ _quat_matrix(pose[3:]).T + pose[:3]


def chamfer_mm(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance in mm (see the module docs)."""
    from scipy.spatial import cKDTree

    return 500.0 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def reconstruct(method: str, cloud: dict[str, np.ndarray], train: bool, resolution: int) -> np.ndarray:
    """Surface samples of the ``method`` ("ugpis" or "gpis") reconstruction of ``cloud``."""
    from fistd.surface import GPIS, UGPIS

    if method == "ugpis":
        model: Any = UGPIS(cloud["points"], cloud["free"], resolution=resolution).fit(train=train)
    else:
        model = GPIS(cloud["points"], cloud["normals"], d_n=GPIS_D_N, resolution=resolution).fit(train=train)
    pts, _ = model.sample_surface(N_SAMPLES)
    if len(pts) == 0:
        raise RuntimeError("no surface found")
    return pts


def table(
    object_ids: list[str], pokes: list[int], seed: int, train: bool, resolution: int, progress: bool = True
) -> tuple[str, dict[tuple[str, int, str], float]]:
    import gymnasium

    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import SpreadPokes

    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    jobs = [(o, n) for o in object_ids for n in pokes]
    bar = tqdm(total=len(jobs), desc="reconstruction", disable=not progress) if tqdm else None
    res: dict[tuple[str, int, str], float] = {}
    sizes: dict[tuple[str, int], tuple[int, int]] = {}
    try:
        for obj, n in jobs:
            env = gymnasium.make("fistd/TactileExplore-v0", object_id=obj, max_touches=n)
            try:
                cloud, info = explore(env, SpreadPokes(n, seed=seed), n, seed)
                truth = true_surface_points(info, N_SAMPLES, seed)
            finally:
                env.close()
            sizes[(obj, n)] = (len(cloud["points"]), len(cloud["free"]))
            for method in ("ugpis", "gpis"):
                try:
                    pts = reconstruct(method, cloud, train, resolution)
                    res[(obj, n, method)] = chamfer_mm(pts, truth)
                except (RuntimeError, ValueError):
                    res[(obj, n, method)] = float("nan")
            if bar:
                bar.update(1)
                bar.set_postfix_str(f"{obj} x{n}")
    except KeyboardInterrupt:
        print("interrupted: partial table", file=sys.stderr)
    finally:
        if bar:
            bar.close()

    def fmt(v: float | None) -> str:
        return "—" if v is None else ("fail" if np.isnan(v) else f"{v:.1f}")

    head = "| object | " + " | ".join(f"uGPIS {n} | GPIS {n}" for n in pokes) + " | contacts / free points |"
    sep = "|---|" + "---|---|" * len(pokes) + "---|"
    lines = [head, sep]
    for obj in object_ids:
        cells = []
        for n in pokes:
            cells += [fmt(res.get((obj, n, "ugpis"))), fmt(res.get((obj, n, "gpis")))]
        sz = " ; ".join(f"{sizes[(obj, n)][0]}/{sizes[(obj, n)][1]}" for n in pokes if (obj, n) in sizes)
        lines.append(f"| {obj} | " + " | ".join(cells) + f" | {sz} |")
    cells = []
    for n in pokes:
        for method in ("ugpis", "gpis"):
            v = [res[(o, n, method)] for o in object_ids if (o, n, method) in res]
            ok = [x for x in v if not np.isnan(x)]
            cells.append(
                f"{np.mean(ok):.1f}" + (f" ({len(v) - len(ok)} fail)" if len(ok) < len(v) else "")
                if ok
                else "—"
            )
    lines.append("| **mean** | " + " | ".join(cells) + " | |")
    return "\n".join(lines), res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fistd reconstruction",
        description="Chamfer distance (mm) of uGPIS and GPIS surfaces after scripted pokes (paper IV-C).",
    )
    ap.add_argument("--objects", nargs="+", default=OBJECTS, help="YCB ids (default: the paper's nine)")
    ap.add_argument("--pokes", nargs="+", type=int, default=POKES, help="poke budgets (default 16 32 64)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train", action="store_true", help="train hyper-parameters (Adam, 200 epochs, lr 0.1)")
    ap.add_argument("--resolution", type=int, default=64, help="marching-cubes samples on the longest axis")
    ap.add_argument("--out", help="also write the markdown table to this file")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if any(n < 1 for n in args.pokes):
        ap.error("poke budgets must be >= 1")
    t0 = time.perf_counter()
    md, _ = table(args.objects, args.pokes, args.seed, args.train, args.resolution, not args.no_progress)
    print(md)
    print(
        f"\nChamfer distance (mm) = 1/2 (mean_a min_b |a-b| + mean_b min_a |a-b|), {N_SAMPLES} samples each; "
        f"uGPIS defaults for every object, GPIS d_n = {GPIS_D_N * 1000:.0f} mm; "
        f"{'trained (Adam 200 x 0.1)' if args.train else 'fixed hyper-parameters'}; seed {args.seed}; "
        f"{time.perf_counter() - t0:.0f} s"
    )
    if args.out:
        with open(args.out, "w") as f:
            f.write(md + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
