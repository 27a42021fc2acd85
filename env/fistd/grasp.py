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
from fistd._core import Grasp, TableTrialResult, TrialResult

__all__ = [
    "Grasp",
    "TableTrialResult",
    "approach_collision",
    "reachable_above_table",
    "TrialResult",
    "collides",
    "detect",
    "lowest_point",
    "model_cloud",
    "rest_on_table",
    "trial",
    "ycb_table",
]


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
    return _core.grasp_detect(*_detection_input(points, normals, com), **params)


def _detection_input(points, normals, com) -> tuple[np.ndarray, np.ndarray, list[float] | None]:
    """Points, normals and centre of mass as the ``_core`` detection calls take them."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = np.ascontiguousarray(normals, dtype=np.float64)
    if p.ndim != 2 or n.ndim != 2:
        raise ValueError(f"points and normals must be (N, 3) arrays, got {p.shape} and {n.shape}")
    c = None if com is None else np.asarray(com, dtype=np.float64).reshape(-1).tolist()
    return p, n, c


def _table_height(table: bool | float | None) -> float | None:
    """``table`` as the plane's height for ``_core`` (None: at the object's lowest point)."""
    if table is True:
        return None
    if isinstance(table, bool) or not isinstance(table, (int, float, np.floating, np.integer)):
        raise ValueError(
            "table must be False, True (the plane at the object's lowest point) or a height in m, "
            f"got {table!r}"
        )
    if not np.isfinite(table):
        raise ValueError(f"the table height must be finite (m), got {table}")
    return float(table)


def trial(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    table: bool | float = False,
    **params: Any,
) -> TrialResult | TableTrialResult:
    """Tries ``grasp`` on the object (a YCB id or ``Mesh``) at ``object_pose`` in rapier.

    ``table=False`` (today's trial): the object (convex decomposition, cached per mesh) is held still
    while the fingers close under motor control for ``close_time`` (0.4 s) without gravity, the palm
    fixed at the grasp pose, then gravity acts for ``hold_time`` (1 s). ``success`` means the centre
    of mass moved at most ``max_displacement`` (0.02 m) under gravity and both fingers still touch
    the object. Returns a ``TrialResult``.

    ``table=True`` (a plane at the object's lowest point at ``object_pose``) or a table height (m):
    the pick from a table (docs/grasping.md). The object settles on the table (``settle_time``, 1 s
    at most; the grasp moves with it), the open gripper comes in along its approach axis from
    ``approach_distance`` (0.1 m) back, swept in ``approach_step`` (5 mm) steps against the table
    and the object, closes with the object free on the table (``max_torque``, 3 N·m per finger,
    37.5 N at the fingertip), lifts ``lift_height`` (0.1 m) at ``lift_speed`` (0.1 m/s,
    ``lift_acceleration`` 1 m/s² at both ends) and holds for ``hold_time`` (1 s). ``success``: the
    object rose at least 0.8 × ``lift_height``, moved at most ``max_displacement`` relative to the
    gripper while held and both fingers still touch it; otherwise ``failure`` says why
    ("approach collides with the table", "approach collides with the object", ...). The table's
    friction is ``table_friction`` (0.5). ``fix_while_closing`` does not apply. Returns a
    ``TableTrialResult``.

    Unknown or out-of-range parameters raise ``ValueError`` naming the valid ones.
    """
    mesh = _mesh(object_id)
    if table is False:
        return _core.grasp_trial(mesh, _pose(object_pose), grasp, **params)
    return _core.grasp_table_trial(mesh, _pose(object_pose), grasp, _table_height(table), **params)


def check_trial_params(params: dict[str, Any], table: bool | float = False) -> None:
    """Raises ``ValueError`` (naming the valid keys) if :func:`trial` would refuse ``params``
    (with ``table``: as the table trial reads them), without running a trial."""
    _core.check_trial_params(table is not False, **params)


def rest_on_table(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    table: bool | float = True,
    friction: float = 0.5,
    max_time: float = 5.0,
    rest_time: float = 0.5,
) -> np.ndarray:
    """The object dropped at ``object_pose`` onto a table (``True``: at its lowest point there, or a
    height in m) and left to settle until it has been still for ``rest_time`` s (a rocking object is
    still for a moment at each turn), at most ``max_time`` s: its resting pose, 7 floats."""
    if table is False:
        raise ValueError("rest_on_table needs a table: True (at the object's lowest point) or a height in m")
    mesh = _mesh(object_id)
    height = _table_height(table)
    rest = _core.grasp_rest_on_table(
        mesh, _pose(object_pose), height, float(friction), float(max_time), float(rest_time)
    )
    return np.asarray(rest, dtype=np.float64)


def lowest_point(object_id: str | _objects.Mesh, object_pose: Sequence[float] | np.ndarray) -> float:
    """The world height of the object's lowest vertex at ``object_pose``: where ``table=True`` puts
    the table."""
    from scipy.spatial.transform import Rotation

    p = np.asarray(_pose(object_pose))
    v = Rotation.from_quat(p[3:]).apply(_mesh(object_id).vertices)
    return float(v[:, 2].min() + p[2])


def collides(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    table: bool | float = False,
    **gripper: Any,
) -> bool:
    """Whether the open gripper of ``grasp`` intersects the object's true surface (convex parts), or,
    with ``table`` (``True``: a plane at the object's lowest point, or a height in m), dips below the
    table."""
    mesh = _mesh(object_id)
    height = None
    if table is not False:
        height = _table_height(table)
        height = lowest_point(mesh, object_pose) if height is None else height
    return _core.grasp_collides(mesh, _pose(object_pose), grasp, height, **gripper)


def model_cloud(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    n: int = 16384,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points and outward normals sampled uniformly by area on the object's surface, world."""
    return _core.grasp_model_cloud(_mesh(object_id), _pose(object_pose), int(n), int(seed))


def approach_collision(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    table: bool | float = True,
    with_object: bool = True,
    approach_distance: float = 0.1,
    approach_step: float = 0.005,
    **gripper: Any,
) -> str | None:
    """What the open gripper of ``grasp`` strikes on its way in along its approach axis, as the table
    trial sweeps it (from ``approach_distance`` back, in ``approach_step`` steps, the grasp pose
    included): ``"approach collides with the table"`` (``table``: ``True`` for a plane at the
    object's lowest point, or a height in m), ``"approach collides with the object"`` (only with
    ``with_object``), or None when the way is clear.

    ``with_object=False`` is what a planner can check without knowing the object's hidden side: the
    support plane only (``table2 --plan-with-table``)."""
    if table is False:
        raise ValueError(
            "approach_collision needs a table: True (at the object's lowest point) or a height in m"
        )
    return _core.grasp_approach_collision(
        _mesh(object_id),
        _pose(object_pose),
        grasp,
        _table_height(table),
        bool(with_object),
        float(approach_distance),
        float(approach_step),
        **gripper,
    )


def reachable_above_table(
    grasps: list[Grasp],
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    table: float,
) -> list[Grasp]:
    """The grasps (order kept) whose gripper stays above the table at ``table`` (m) all the way in,
    open, and while its fingers close towards their contacts: a planner that knows its support plane,
    not the object's hidden side."""
    mesh = _mesh(object_id)
    height = _table_height(table)
    if height is None:
        raise ValueError("reachable_above_table needs the table's height (m)")
    return [
        g
        for g in grasps
        if approach_collision(mesh, object_pose, g, height, with_object=False) is None
        and not _core.grasp_closing_below_table(g, height)
    ]


#: Depths (m) :func:`detect_above_table` falls back on (``TABLE_DEPTHS`` of ``src/pipeline.rs``).
TABLE_DEPTHS: tuple[float, ...] = tuple(_core.TABLE_DEPTHS)


def detect_above_table(
    points: np.ndarray,
    normals: np.ndarray,
    table: float,
    com: Sequence[float] | np.ndarray | None = None,
    fallback_depths: Sequence[float] | None = None,
    **params: Any,
) -> list[Grasp]:
    """Grasps for a pick from a table at height ``table`` (m), best first: :func:`detect`'s grasps
    that :func:`reachable_above_table` keeps (the gripper above the table on the way in and while
    its fingers close; the object's hidden side is not consulted). If none survives at the
    detection's depths (the paper's D = {0.02, 0.04} m), detection runs again at
    ``fallback_depths`` (default :data:`TABLE_DEPTHS`, 5 and 10 mm; ``()`` for none), where the
    fingertips stop short of the table under a flat object — scissors or cutlery lying flat get no
    grasp at D (docs/grasping.md). ``params`` as for :func:`detect`; the env's grasp reward on a
    table plans the same way."""
    height = _table_height(table)
    if height is None:
        raise ValueError("detect_above_table needs the table's height (m)")
    p, n, c = _detection_input(points, normals, com)
    fb = None if fallback_depths is None else [float(d) for d in fallback_depths]
    return _core.grasp_detect_above_table(p, n, height, c, fb, **params)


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
    table: bool = False,
    plan_with_table: bool = False,
) -> list[dict[str, Any]]:
    """The top-ranked full-model grasp of every installed YCB object, tried in rapier.

    Each object (in ``objects.available()`` order, the first ``limit`` of them) is put at a pose
    drawn from one ``numpy`` generator seeded with ``seed``; ``n_points`` area-uniform samples of
    its mesh there (with outward normals) are the cloud, its centre of mass is known (so the soft
    contact and mass distribution criteria apply), and the best-scored grasp is tried with
    :func:`trial`; ``detect_params`` and ``trial_params`` override their defaults. Returns one row
    per object: ``object``, ``grasps`` (how many were detected),
    ``score``, ``held`` (None when there was no grasp) and ``displacement`` (m).

    With ``table=True`` each object is first dropped at its drawn pose onto a table at its lowest
    point there and settled (:func:`rest_on_table`); the cloud is sampled at the resting pose and the
    grasp tried with the table trial (``trial(..., table=height)``); rows also hold ``failure``.
    With ``plan_with_table`` too, grasps whose gripper would dip below the table on the way in are
    dropped before the top one is picked, with the shallow second pass of
    :func:`detect_above_table`.
    """
    if plan_with_table and not table:
        raise ValueError("plan_with_table needs table=True")
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    rows = []
    ids = _objects.available()[:limit]
    for object_id in tqdm(ids, desc="top grasp per YCB object", disable=not progress):
        mesh = _objects.load(object_id)
        pose = _random_pose(rng)
        height: float | bool = False
        if table:
            height = lowest_point(mesh, pose)
            pose = rest_on_table(mesh, pose, height)
        p, n = model_cloud(mesh, pose, n_points, seed)
        if plan_with_table:
            grasps = detect_above_table(p, n, height, com=pose[:3], **(detect_params or {}))
        else:
            grasps = detect(p, n, com=pose[:3], **(detect_params or {}))
        row: dict[str, Any] = {"object": object_id, "grasps": len(grasps), "score": None}
        row.update(held=None, displacement=None)
        if table:
            row["failure"] = None
        if grasps:
            r = trial(mesh, pose, grasps[0], table=height, **(trial_params or {}))
            row.update(score=grasps[0].score, held=r.success, displacement=r.displacement)
            if table:
                row["failure"] = r.failure
        rows.append(row)
    return rows


def format_ycb_table(rows: list[dict[str, Any]]) -> str:
    """Markdown for :func:`ycb_table` rows, with the overall success rate last (and, for table-trial
    rows, a failure column and a count of each failure)."""
    table = any("failure" in r for r in rows)
    head = "| object | grasps | top score | top grasp held | displacement (mm) |"
    lines = [head + (" failure |" if table else ""), "|---|---|---|---|---|" + ("---|" if table else "")]
    for r in rows:
        held = "no grasp" if r["held"] is None else ("yes" if r["held"] else "no")
        score = "" if r["score"] is None else f"{r['score']:.3f}"
        disp = "" if r["displacement"] is None else f"{1e3 * r['displacement']:.1f}"
        line = f"| {r['object']} | {r['grasps']} | {score} | {held} | {disp} |"
        if table:
            line += f" {r.get('failure') or ''} |"
        lines.append(line)
    wins = sum(bool(r["held"]) for r in rows)
    lines.append(
        f"\ntop-ranked full-model grasp held on {wins}/{len(rows)} objects "
        f"({100.0 * wins / max(len(rows), 1):.1f}%; the paper's full-model row of Table II: 83.3-86.7%)"
    )
    if table:
        counts: dict[str, int] = {}
        for r in rows:
            if r.get("failure"):
                counts[r["failure"]] = counts.get(r["failure"], 0) + 1
        lines.append("failures: " + (", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) or "none"))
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
    ap.add_argument(
        "--table",
        action="store_true",
        help="drop each object on a table at its drawn pose, let it settle, and pick it with the table "
        "trial (approach, close, lift 10 cm, hold 1 s) instead of today's trial",
    )
    ap.add_argument(
        "--plan-with-table",
        action="store_true",
        help="with --table: drop grasps whose gripper would dip below the table on the way in before "
        "picking the top one (the planner knows its support plane)",
    )
    ap.add_argument("--out", help="also write the markdown table to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    if args.plan_with_table and not args.table:
        ap.error("--plan-with-table needs --table")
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
            args.objects,
            args.seed,
            args.points,
            not args.no_progress,
            detect_params,
            trial_params,
            table=args.table,
            plan_with_table=args.plan_with_table,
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
    trial_kind = "table trial" if args.table else "today's trial"
    if args.plan_with_table:
        trial_kind += ", planner knows the table"
    print(
        f"{trial_kind}, seed {args.seed}, {args.points} points per object, {overrides or 'defaults'}, "
        f"{took:.0f} s"
    )
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
