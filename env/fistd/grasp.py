"""Grasp detection (Alg. 2) and grasp trials for the Taurus two-finger gripper (FIST-D, Section III-C).

The grasp frame (Fig. 4(a)): origin at the grasp centre between the fingertips; ``x`` points from the
fingers back to the palm (along the outward surface normal at the interest point, the gripper
approaches along ``-x``); the fingers close along ``y``; ``z = x × y`` is the pivot axis. ``opening``
is each finger's angle outwards from parallel, ``roll`` the rotation about ``x`` from the Darboux
frame, ``depth`` the distance of the grasp centre below the interest point.

Poses are 7 floats ``(x, y, z, qx, qy, qz, qw)`` in world metres, quaternions scalar-last.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fistd import _core
from fistd import objects as _objects
from fistd._core import Grasp, TrialResult

__all__ = ["Grasp", "TrialResult", "collides", "detect", "model_cloud", "trial", "ycb_table"]


def _mesh(obj: str | _objects.Mesh) -> _objects.Mesh:
    return _objects.load(obj) if isinstance(obj, str) else obj


def _pose(pose: Sequence[float] | np.ndarray) -> list[float]:
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.shape != (7,):
        raise ValueError(f"a pose has 7 numbers (x, y, z, qx, qy, qz, qw), got shape {p.shape}")
    return p.tolist()


def detect(
    points: np.ndarray,
    normals: np.ndarray,
    com: Sequence[float] | np.ndarray | None = None,
    **params: Any,
) -> list[Grasp]:
    """Detects grasps on ``(N, 3)`` points with unit outward ``normals`` (world metres), best score first.

    With ``com`` (the centre of mass, world) the soft contact and mass distribution criteria apply.
    ``params`` override the paper's defaults: ``n_interest`` (128), ``rolls``, ``openings``, ``depths``,
    ``min_score`` (0.5), ``max_angle`` (π/3), ``collision_margin`` (0.002 m), ``contact_patch``
    (0.003 m), ``frame_radius`` (0.01 m), ``min_normal_agreement`` (0.95),
    ``soft_contact_distance`` (0.05 m), ``soft_contact_angle`` (π/3), ``max_volume_ratio`` (3),
    ``gravity`` and the gripper dimensions (``finger_length`` ...). Bad input raises ``ValueError``.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = np.ascontiguousarray(normals, dtype=np.float64)
    if p.ndim != 2 or n.ndim != 2:
        raise ValueError(f"points and normals must be (N, 3) arrays, got {p.shape} and {n.shape}")
    c = None if com is None else np.asarray(com, dtype=np.float64).reshape(-1).tolist()
    return _core.grasp_detect(p, n, c, **params)


def trial(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    **params: Any,
) -> TrialResult:
    """Tries ``grasp`` on the object (a YCB id or ``Mesh``) at ``object_pose`` in rapier.

    The object is a free dynamic body (convex decomposition, cached per mesh); the palm is fixed at
    the grasp pose; the fingers close under motor control for ``close_time`` (0.4 s) without gravity,
    then gravity acts for ``hold_time`` (1 s). ``success`` means the centre of mass moved at most
    ``max_displacement`` (0.02 m) under gravity and both fingers still touch the object.
    """
    return _core.grasp_trial(_mesh(object_id), _pose(object_pose), grasp, **params)


def collides(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    **gripper: Any,
) -> bool:
    """Whether the open gripper of ``grasp`` intersects the object's true surface (convex parts)."""
    return _core.grasp_collides(_mesh(object_id), _pose(object_pose), grasp, **gripper)


def model_cloud(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    n: int = 16384,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points and outward normals sampled uniformly by area on the object's surface, world."""
    return _core.grasp_model_cloud(_mesh(object_id), _pose(object_pose), int(n), int(seed))


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random orientation and a position within 2 cm of the origin, as 7 floats."""
    from scipy.spatial.transform import Rotation

    q = Rotation.random(random_state=rng).as_quat()
    return np.concatenate([rng.uniform(-0.02, 0.02, 3), q])


def ycb_table(
    limit: int | None = None,
    seed: int = 0,
    n_points: int = 16384,
    progress: bool = True,
    detect_params: dict[str, Any] | None = None,
    trial_params: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The top-ranked full-model grasp of every installed YCB object, tried in rapier.

    Each object (in ``objects.available()`` order, the first ``limit`` of them) is put at a pose
    drawn from one ``numpy`` generator seeded with ``seed``; ``n_points`` area-uniform samples of
    its mesh there (with outward normals) are the cloud, its centre of mass is known (so the soft
    contact and mass distribution criteria apply), and the best-scored grasp is tried with
    :func:`trial`; ``detect_params`` and ``trial_params`` override their defaults. Returns one row
    per object: ``object``, ``grasps`` (how many were detected),
    ``score``, ``held`` (None when there was no grasp) and ``displacement`` (m).
    """
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    rows = []
    ids = _objects.available()[:limit]
    for object_id in tqdm(ids, desc="top grasp per YCB object", disable=not progress):
        mesh = _objects.load(object_id)
        pose = _random_pose(rng)
        p, n = model_cloud(mesh, pose, n_points, seed)
        grasps = detect(p, n, com=pose[:3], **(detect_params or {}))
        row: dict[str, Any] = {"object": object_id, "grasps": len(grasps), "score": None}
        row.update(held=None, displacement=None)
        if grasps:
            r = trial(mesh, pose, grasps[0], **(trial_params or {}))
            row.update(score=grasps[0].score, held=r.success, displacement=r.displacement)
        rows.append(row)
    return rows


def format_ycb_table(rows: list[dict[str, Any]]) -> str:
    """Markdown for :func:`ycb_table` rows, with the overall success rate last."""
    lines = ["| object | grasps | top score | top grasp held | displacement (mm) |", "|---|---|---|---|---|"]
    for r in rows:
        held = "no grasp" if r["held"] is None else ("yes" if r["held"] else "no")
        score = "" if r["score"] is None else f"{r['score']:.3f}"
        disp = "" if r["displacement"] is None else f"{1e3 * r['displacement']:.1f}"
        lines.append(f"| {r['object']} | {r['grasps']} | {score} | {held} | {disp} |")
    wins = sum(bool(r["held"]) for r in rows)
    lines.append(
        f"\ntop-ranked full-model grasp held on {wins}/{len(rows)} objects "
        f"({100.0 * wins / max(len(rows), 1):.1f}%; the paper's full-model row of Table II: 83.3-86.7%)"
    )
    return "\n".join(lines)


def _key_value(text: str) -> tuple[str, Any]:
    """``key=value`` with the value read as a bool (true/false), an integer, a number (inf allowed) or a
    comma-separated list of numbers."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ValueError(f"expected KEY=VALUE, got {text!r}")
    low = value.strip().lower()
    if low in ("true", "false"):
        return key, low == "true"
    try:
        return key, int(value)
    except ValueError:
        pass
    try:
        return key, float(value)
    except ValueError:
        pass
    try:
        return key, [float(v) for v in value.strip("[]").split(",")]
    except ValueError:
        raise ValueError(f"{key}: {value!r} is not a bool, a number or a comma-separated list") from None


def main(argv: list[str] | None = None) -> int:
    """``fistd grasp-table``: the top-ranked full-model grasp of every YCB object, held or not."""
    import argparse
    import sys
    import time

    ap = argparse.ArgumentParser(
        prog="fistd grasp-table",
        description="Success of the top-ranked full-model grasp (Alg. 2, centre of mass known) on every "
        "installed YCB object at a seeded random pose, tried in rapier.",
    )
    ap.add_argument("--objects", type=int, default=None, help="only the first N objects (default: all)")
    ap.add_argument("--seed", type=int, default=0, help="pose and sampling seed (default 0)")
    ap.add_argument("--points", type=int, default=16384, help="model points per object (default 16384)")
    ap.add_argument(
        "--detect",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a detection parameter of fistd.grasp.detect (repeatable), e.g. centring_tolerance=inf",
    )
    ap.add_argument(
        "--trial",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a trial parameter of fistd.grasp.trial (repeatable), e.g. max_torque=1",
    )
    ap.add_argument("--out", help="also write the markdown table to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    try:
        detect_params = dict(_key_value(s) for s in args.detect)
        trial_params = dict(_key_value(s) for s in args.trial)
    except ValueError as e:
        ap.error(str(e))
    if args.points < 10 or (args.objects is not None and args.objects < 1):
        ap.error("--points must be at least 10 and --objects at least 1")
    t0 = time.perf_counter()
    try:
        rows = ycb_table(
            args.objects, args.seed, args.points, not args.no_progress, detect_params, trial_params
        )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ValueError as e:
        print(f"fistd grasp-table: {e}", file=sys.stderr)
        return 2
    table = format_ycb_table(rows)
    print(table)
    overrides = " ".join([f"--detect {s}" for s in args.detect] + [f"--trial {s}" for s in args.trial])
    took = time.perf_counter() - t0
    print(f"seed {args.seed}, {args.points} points per object, {overrides or 'defaults'}, {took:.0f} s")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
