"""Table III of the paper (Section IV-E): the whole FIST-D framework, from touch to a grasp that
holds.

Each object is observed by the tactile test set's three scripted patterns (``spread``, ``random``,
``strokes``; :mod:`fistd.recognition.testset`). Each observation goes through the pipeline of
Fig. 2:

1. **recognise**: Triangle-Net on 512 of its contacts (Section IV-B), then scaled registration of
   the top 5 candidates (:meth:`fistd.Recognizer.recognize`);
2. **model-based path**, when registration succeeds (loss below the calibrated threshold): the
   recognised CAD model is placed where registration put it (the inverse of the tactile → model
   similarity), sampled with 16,384 points, and Alg. 2 runs on it with its centre of mass;
3. **model-free path** otherwise: uGPIS on all contacts and free-space points (fixed
   hyper-parameters; ``--train`` runs the paper's 200 Adam epochs), upsampled to 16,384 points,
   and Alg. 2 without a centre of mass;
4. the best ``grasps`` (3, as the paper: "each observation is evaluated for three grasps") are
   tried on the *true* object at its true pose in rapier trials; a grasp whose open gripper
   intersects the true object counts as a failure (it could not be executed).

Scenario 1 uses the support set's objects, scenario 2 objects outside it. Run ``fistd table3``
(or ``python -m fistd.table3``); ``--help`` lists options.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

N_POINTS = 16384
GRASPS = 3
#: (total grasps, model-based successes / grasps, model-free successes / grasps, success rate %).
PAPER = {
    "support": (126, (59, 78), (21, 48), 63.5),
    "novel": (90, (1, 3), (31, 87), 35.6),
}


@dataclass
class Outcome:
    """One observation's pass through the pipeline."""

    object_id: str
    pattern: str
    path: str  # "model" or "free"
    recognised: str  # the recognised id (model path) or "" (model-free)
    grasps: int  # grasps tried
    successes: int


def novel_objects(n: int = 10) -> list[str]:
    """``n`` YCB objects outside the support set, evenly spread over the sorted remainder."""
    from fistd import objects
    from fistd.recognition import SUPPORT_SET

    rest = sorted(set(objects.available()) - set(SUPPORT_SET))
    if n >= len(rest) or n <= 1:
        return rest[: max(n, 0)]
    return [rest[round(i * (len(rest) - 1) / (n - 1))] for i in range(n)]


def model_in_world(mesh: Any, transform: np.ndarray, scale: float, n: int, seed: int):
    """``n`` points and normals of ``mesh`` mapped into the world by the inverse of the tactile →
    model similarity ``x -> scale R x + t`` found by registration, and the model's centre of mass
    (its object-frame origin) there."""
    from fistd import grasp as fg

    pts, nrm = fg.model_cloud(mesh, [0, 0, 0, 0, 0, 0, 1], n, seed)
    r, t = transform[:3, :3] / scale, transform[:3, 3]
    # y = s R x + t  =>  x = R^T (y - t) / s
    world = (pts - t) @ r / scale
    normals = nrm @ r
    com = (-t) @ r / scale
    return world, normals, com


def framework_grasps(
    recognizer: Any,
    cloud: dict[str, np.ndarray],
    seed: int,
    train: bool = False,
    ugpis_sheet: str = "both",
) -> tuple[str, str, list[Any]]:
    """The FIST-D framework (Fig. 2) on one tactile cloud (``points``, ``normals``, ``free``;
    world): recognise on 512 points; on success detect grasps on the registered CAD model
    (``"model"``), else on the uGPIS surface (``"free"``; ``ugpis_sheet`` as
    ``fistd.UGPIS.sample_surface``: ``"both"``, the whole surface, or ``"void"``, the sheet facing
    the sensed free space, as the env plans). Returns ``(path, recognised id or "", grasps best
    first)``."""
    from fistd import grasp as fg
    from fistd import objects
    from fistd.recognition.dataset import downsample
    from fistd.surface import UGPIS

    pts, nrm = cloud["points"], cloud["normals"]
    p512, n512 = downsample(pts, nrm, 512, seed)
    rec = recognizer.recognize(p512, n512)
    if rec.success:
        wp, wn, com = model_in_world(objects.load(rec.object_id), rec.transform, rec.scale, N_POINTS, seed)
        return "model", rec.object_id, fg.detect(wp, wn, com=com)
    try:
        up, un = UGPIS(pts, cloud["free"]).fit(train=train).sample_surface(N_POINTS, sheet=ugpis_sheet)
        found = fg.detect(up, un) if len(up) >= 10 else []
    except (ValueError, RuntimeError):
        found = []
    return "free", "", found


def run_observation(
    recognizer: Any,
    object_id: str,
    pattern: str,
    seed: int,
    grasps: int,
    train: bool = False,
    ugpis_sheet: str = "both",
) -> Outcome:
    """Observes ``object_id`` with ``pattern`` and runs the framework on it."""
    from fistd import grasp as fg
    from fistd import objects
    from fistd.recognition.testset import observe_cloud

    cloud, pose = observe_cloud(object_id, pattern, seed)
    if len(cloud["points"]) < 3:
        return Outcome(object_id, pattern, "free", "", grasps, 0)
    path, recognised, found = framework_grasps(recognizer, cloud, seed, train, ugpis_sheet)
    mesh = objects.load(object_id)
    wins = 0
    for g in found[:grasps]:
        if not fg.collides(mesh, pose, g) and fg.trial(mesh, pose, g).success:
            wins += 1
    return Outcome(object_id, pattern, path, recognised, grasps, wins)


def run(
    support: list[str],
    novel: list[str],
    grasps: int = GRASPS,
    seed: int = 0,
    progress: bool = True,
    train: bool = False,
    ugpis_sheet: str = "both",
) -> dict[str, list[Outcome]]:
    """Both scenarios: ``{"support": [...], "novel": [...]}`` (``ugpis_sheet``: the model-free
    path's uGPIS sheet, :func:`framework_grasps`)."""
    from tqdm import tqdm

    from fistd.recognition import Recognizer
    from fistd.recognition.testset import PATTERNS

    recognizer = Recognizer.default()
    jobs = [("support", o) for o in support] + [("novel", o) for o in novel]
    out: dict[str, list[Outcome]] = {"support": [], "novel": []}
    bar = tqdm(total=len(jobs) * len(PATTERNS), desc="table3", disable=not progress)
    try:
        for scenario, oid in jobs:
            for k, pattern in enumerate(PATTERNS):
                bar.set_postfix_str(f"{oid} {pattern}")
                out[scenario].append(
                    run_observation(recognizer, oid, pattern, seed + k, grasps, train, ugpis_sheet)
                )
                bar.update()
    except KeyboardInterrupt:
        print("interrupted: the table covers the observations done so far", file=sys.stderr)
    bar.close()
    return out


def summarize(rows: list[Outcome]) -> dict[str, Any]:
    """Total grasps, (successes, grasps) per path, and the overall success rate (%)."""
    model = [r for r in rows if r.path == "model"]
    free = [r for r in rows if r.path == "free"]
    total = sum(r.grasps for r in rows)
    wins = sum(r.successes for r in rows)
    return {
        "total": total,
        "model": (sum(r.successes for r in model), sum(r.grasps for r in model)),
        "free": (sum(r.successes for r in free), sum(r.grasps for r in free)),
        "rate": 100.0 * wins / total if total else 0.0,
        "model_correct": sum(r.recognised == r.object_id for r in model),
        "model_observations": len(model),
    }


def format_table(results: dict[str, list[Outcome]]) -> str:
    """Markdown: ours beside the paper's numbers."""
    lines = [
        "| Object type | Total grasps (paper) | Model-based grasps (paper) | Model-free grasps (paper) "
        "| Success rate (paper) |",
        "|---|---|---|---|---|",
    ]
    names = {"support": "Support set objects", "novel": "Novel objects"}
    for key, name in names.items():
        if not results.get(key):
            continue
        s, p = summarize(results[key]), PAPER[key]
        lines.append(
            f"| {name} | {s['total']} ({p[0]}) | {s['model'][0]}/{s['model'][1]} ({p[1][0]}/{p[1][1]}) "
            f"| {s['free'][0]}/{s['free'][1]} ({p[2][0]}/{p[2][1]}) | {s['rate']:.1f} % ({p[3]} %) |"
        )
    notes = []
    for key, name in names.items():
        if results.get(key):
            s = summarize(results[key])
            notes.append(
                f"{name}: {s['model_observations']} observations took the model-based path, "
                f"{s['model_correct']} of them with the right object."
            )
    return "\n".join(lines) + "\n\n" + " ".join(notes)


def main(argv: list[str] | None = None) -> int:
    from fistd.recognition import SUPPORT_SET

    ap = argparse.ArgumentParser(
        prog="fistd table3", description="Table III: the whole framework, touch to grasp (paper IV-E)."
    )
    ap.add_argument("--support", nargs="*", default=None, help="support-set ids (default: all 24)")
    ap.add_argument("--novel", nargs="*", default=None, help="novel ids (default: 10 outside the set)")
    ap.add_argument("--grasps", type=int, default=GRASPS, help="grasps tried per observation (3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train", action="store_true", help="train uGPIS as the paper (Adam, 200 epochs)")
    ap.add_argument(
        "--ugpis-sheet",
        default="both",
        choices=("both", "void"),
        help="the uGPIS surface the model-free path plans on: the whole shell, as Section III-B extracts "
        "it (both, default), or its sheet facing the sensed free space (void, as the env plans)",
    )
    ap.add_argument("--out", default=None, help="also write the markdown table to this file")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.grasps < 1:
        ap.error(f"--grasps must be at least 1, got {args.grasps}")
    support = list(SUPPORT_SET) if args.support is None else args.support
    novel = novel_objects() if args.novel is None else args.novel
    outside = [o for o in support if o not in SUPPORT_SET]
    if outside:
        ap.error(f"not in the support set: {outside}; valid: {list(SUPPORT_SET)}")
    inside = [o for o in novel if o in SUPPORT_SET]
    if inside:
        ap.error(f"novel objects must lie outside the support set, got {inside}")
    t = time.time()
    results = run(support, novel, args.grasps, args.seed, not args.no_progress, args.train, args.ugpis_sheet)
    table = format_table(results) + f"\n\nseed {args.seed}, {time.time() - t:.0f} s"
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
