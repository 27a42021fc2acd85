"""Table II of the paper (Section IV-D): grasps detected on (1) raw tactile clouds, (2) uGPIS upsampled
clouds and (3) the full object model, for the mug (A), the scissors (B) and the Phillips
screwdriver (C).

For each object one episode of ``fistd/TactileExplore-v0`` is run with ``SpreadPokes(pokes, seed)``
(64 pokes by default; ``--policy`` picks another scripted policy of ``fistd.policies``). Its tactile
cloud (contacts and outward normals, world) is row (1); uGPIS fitted on the contacts and free-space
points and sampled with 16,384 points is row (2); 16,384 area-uniform samples of the true mesh at the
true pose, with the centre of mass known, are row (3).
Columns: ① grasps detected (Alg. 2 with the paper's search grid), ② of them collision free against
the true object (the open gripper's boxes against the mesh's convex decomposition), ③ success of
the best-ranked (up to) 30 collision-free grasps in rapier trials, ④ = ③ × ② / ①.

With ``--table`` each object rests on the env's table (``table=True``: dropped and settled, the
probe kept above the table) instead of floating fixed, and ③ uses the table trial (approach swept
against table and object, close with the object free, lift 10 cm, hold 1 s; docs/grasping.md).
``--noise POS_M NORMAL_DEG [MISS]`` makes the sensor noisy (the env's ``contact_noise``), and
``--movable`` (with ``--table``) lets each touch push the object, so that its cloud is inconsistent.

Run ``fistd table2`` (or ``python -m fistd.table2``); ``--help`` lists options.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from fistd.policies import POLICIES
from fistd.text import plain

OBJECTS = {"A": "025_mug", "B": "037_scissors", "C": "043_phillips_screwdriver"}
ROWS = ["(1) Raw points", "(2) uGPIS", "(3) Full model"]
N_UPSAMPLED = 16384
MAX_TRIALS = 30

# The paper's Table II: (total, collision free, successes, trials) per row and object.
PAPER = {
    ("(1) Raw points", "A"): (101, 29, 18, 29),
    ("(1) Raw points", "B"): (64, 21, 13, 21),
    ("(1) Raw points", "C"): (269, 44, 25, 30),
    ("(2) uGPIS", "A"): (204, 80, 17, 30),
    ("(2) uGPIS", "B"): (993, 668, 22, 30),
    ("(2) uGPIS", "C"): (844, 276, 23, 30),
    ("(3) Full model", "A"): (74, 74, 26, 30),
    ("(3) Full model", "B"): (1816, 1816, 26, 30),
    ("(3) Full model", "C"): (1085, 1085, 25, 30),
}


def _ugpis() -> Any:
    """The uGPIS class if the surface module has landed, else None."""
    try:
        from fistd.surface import UGPIS
    except ImportError:
        return None
    return UGPIS


def evaluate(
    grasps: list[Any],
    mesh: Any,
    pose: np.ndarray,
    max_trials: int = MAX_TRIALS,
    table: float | None = None,
    trial_params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Columns ①–④ for a list of detected grasps (best first) on ``mesh`` at ``pose``; with ``table``
    (its height, m) ③ runs the table trial, whose approach may also strike the table. ② is the
    gripper at the grasp pose against the object in both cases, as in the paper. ``trial_params``
    override the trial's defaults (``fistd.grasp.trial``: ``friction``, ``max_torque``, ...). The
    result also counts each ``failures`` reason of ③."""
    from fistd import grasp as fg

    free = [g for g in grasps if not fg.collides(mesh, pose, g)]
    tried = free[:max_trials]
    table_arg = False if table is None else table
    results = [fg.trial(mesh, pose, g, table=table_arg, **(trial_params or {})) for g in tried]
    wins = sum(r.success for r in results)
    failures: dict[str, int] = {}
    for r in results:
        reason = getattr(r, "failure", None) or (None if r.success else "dropped")
        if reason:
            failures[reason] = failures.get(reason, 0) + 1
    total = len(grasps)
    overall = (wins / len(tried)) * len(free) / total if total and tried else 0.0
    return {
        "total": total,
        "free": len(free),
        "wins": wins,
        "tried": len(tried),
        "overall": overall,
        "failures": failures,
    }


def env_kwargs(
    object_id: str,
    pokes: int,
    table: bool = False,
    noise: str | tuple[float, ...] | None = None,
    policy: str = "spread",
    movable: bool = False,
) -> dict[str, Any]:
    """The ``fistd/TactileExplore-v0`` arguments of one exploration: ``pokes`` actions (stroke steps
    with ``policy="strokes"``, which moves the probe: ``action_mode="move"``), ``noise`` as the env's
    ``contact_noise``, ``movable`` (needs ``table``) as its ``movable``."""
    if movable and not table:
        raise ValueError("movable needs table=True")
    kwargs: dict[str, Any] = {"object_id": object_id, "max_touches": pokes}
    if table:
        kwargs["table"] = True
    if noise is not None:
        kwargs["contact_noise"] = noise if isinstance(noise, str) else tuple(noise)
    if policy == "strokes":
        kwargs["action_mode"] = "move"
    if movable:
        kwargs["movable"] = True
    return kwargs


def clouds(
    object_id: str,
    pokes: int,
    seed: int,
    table: bool = False,
    noise: str | tuple[float, ...] | None = None,
    policy: str = "spread",
    movable: bool = False,
) -> tuple[dict[str, Any], np.ndarray, float | None]:
    """Runs the scripted exploration (``policy``, a name of ``fistd.policies.POLICIES``) in
    ``fistd/TactileExplore-v0`` set up by :func:`env_kwargs`; returns the tactile cloud (as sensed,
    noise included), the true object pose at the end and, with ``table``, the table's height (else
    None)."""
    import gymnasium as gym

    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import make_policy, step_policy

    explorer = make_policy(policy, pokes, seed=seed)
    env = gym.make("fistd/TactileExplore-v0", **env_kwargs(object_id, pokes, table, noise, policy, movable))
    try:
        if hasattr(explorer, "bind"):  # a policy that needs the env's radii (disambiguate)
            explorer.bind(env)
        obs, info = env.reset(seed=seed)
        for _ in range(pokes):
            obs, _, terminated, truncated, info = step_policy(env, explorer, obs)
            if terminated or truncated:
                break
        cloud, pose = env.unwrapped.tactile_cloud(), np.asarray(info["object_pose"], dtype=np.float64)
        return cloud, pose, float(info["table_height"]) if table else None
    finally:
        env.close()


def run(
    pokes: int = 64,
    seed: int = 0,
    max_trials: int = MAX_TRIALS,
    progress: bool = True,
    table: bool = False,
    plan_with_table: bool = False,
    noise: str | tuple[float, ...] | None = None,
    policy: str = "spread",
    movable: bool = False,
    letters: str = "ABC",
    trial_params: dict[str, Any] | None = None,
    ugpis_sheet: str = "both",
) -> dict:
    """Computes the table: ``{(row, letter): result or None (pending)}``; ``table``: the objects rest
    on a table and grasps are tried with the table trial; ``plan_with_table`` too: the planner drops
    grasps whose gripper would dip below the table on the way in (before column ①), with the
    shallow second pass of ``fistd.grasp.detect_above_table``. ``noise``,
    ``policy`` and ``movable`` set up the exploration (:func:`env_kwargs`); ``letters`` picks the
    objects of :data:`OBJECTS` (default all three); ``trial_params`` override the trial's defaults
    in column ③ (``fistd.grasp.trial``; checked before anything runs); ``ugpis_sheet`` is the sheet
    of the uGPIS shell row (2) plans on (``fistd.UGPIS.sample_surface``: ``"both"``, the whole
    surface as Section III-B extracts it, or ``"void"``, the sheet facing the sensed free space,
    as the env's grasp path plans)."""
    if plan_with_table and not table:
        raise ValueError("plan_with_table needs table=True")
    if movable and not table:
        raise ValueError("movable needs table=True")
    from tqdm import tqdm

    from fistd import grasp as fg
    from fistd import objects

    if trial_params:
        fg.check_trial_params(trial_params, table=table)
    ugpis = _ugpis()
    results: dict[tuple[str, str], Any] = {}

    def plan(points: np.ndarray, normals: np.ndarray, height, **kw) -> list:
        if plan_with_table:
            return fg.detect_above_table(points, normals, height, **kw)
        return fg.detect(points, normals, **kw)

    chosen = {letter: OBJECTS[letter] for letter in letters}
    bar = tqdm(total=len(chosen) * len(ROWS), desc="table2", disable=not progress)
    for letter, object_id in chosen.items():
        mesh = objects.load(object_id)
        bar.set_postfix_str(f"{object_id}: exploring")
        cloud, pose, height = clouds(object_id, pokes, seed, table, noise, policy, movable)
        pts, nrm = cloud["points"], cloud["normals"]
        bar.set_postfix_str(f"{object_id}: raw")
        raw = plan(pts, nrm, height) if len(pts) >= 10 else []
        results[(ROWS[0], letter)] = evaluate(raw, mesh, pose, max_trials, height, trial_params)
        bar.update()
        if ugpis is None:
            results[(ROWS[1], letter)] = None
        else:
            bar.set_postfix_str(f"{object_id}: uGPIS")
            model = ugpis(pts, cloud["free"]).fit()
            up, un = model.sample_surface(N_UPSAMPLED, sheet=ugpis_sheet)
            ugrasps = plan(up, un, height)
            results[(ROWS[1], letter)] = evaluate(ugrasps, mesh, pose, max_trials, height, trial_params)
        bar.update()
        bar.set_postfix_str(f"{object_id}: full model")
        fp, fn = fg.model_cloud(mesh, pose, N_UPSAMPLED, seed)
        full = plan(fp, fn, height, com=pose[:3])
        results[(ROWS[2], letter)] = evaluate(full, mesh, pose, max_trials, height, trial_params)
        bar.update()
    bar.close()
    return results


def format_table(results: dict) -> str:
    """Markdown: ours beside the paper's numbers."""
    lines = [
        "| Data type | Object | ① Total (paper) | ② Collision free (paper) | ③ Success (paper) "
        "| ④ ③×②/① (paper) |",
        "|---|---|---|---|---|---|",
    ]
    for row in ROWS:
        for letter, object_id in OBJECTS.items():
            if (row, letter) not in results:
                continue
            pt, pf, pw, pn = PAPER[(row, letter)]
            paper4 = 100.0 * pw / pn * pf / pt
            r = results.get((row, letter))
            name = f"{letter} {object_id}"
            if r is None:
                lines.append(
                    f"| {row} | {name} | pending uGPIS ({pt}) | pending uGPIS ({pf}) | "
                    f"pending uGPIS ({pw}/{pn}) | pending uGPIS ({paper4:.1f}%) |"
                )
                continue
            lines.append(
                f"| {row} | {name} | {r['total']} ({pt}) | {r['free']} ({pf}) | "
                f"{r['wins']}/{r['tried']} ({pw}/{pn}) | {100.0 * r['overall']:.1f}% ({paper4:.1f}%) |"
            )
    return "\n".join(lines)


def ordering(results: dict) -> dict[str, Any]:
    """Whether ④ follows the paper's order, raw < uGPIS < full model (Section IV-D: 13.6-20.3 %,
    22.2-49.3 %, 83.3-86.7 %): ``objects`` lists the letters whose three cells are strictly
    increasing, ``means`` is ④'s mean over the objects per row (percent) and ``means_ordered`` the
    same test on them. A cell with no grasp counts 0 %, so two empty rows are not ordered (0 < 0 is
    false); a pending cell (``None``, no uGPIS) orders nothing."""
    letters = [L for L in OBJECTS if all((row, L) in results for row in ROWS)]
    scores = {
        L: [None if results[(row, L)] is None else 100.0 * results[(row, L)]["overall"] for row in ROWS]
        for L in letters
    }

    def increasing(v: list) -> bool:
        return None not in v and v[0] < v[1] < v[2]

    complete = bool(letters) and all(None not in v for v in scores.values())
    means = [sum(scores[L][i] for L in letters) / len(letters) for i in range(3)] if complete else []
    return {
        "objects": [L for L in letters if increasing(scores[L])],
        "means": means,
        "means_ordered": complete and increasing(means),
    }


def format_ordering(results: dict) -> str:
    """One line: which objects (and whether the means) have ④ in the paper's order."""
    o = ordering(results)
    objects = ", ".join(f"{L} {OBJECTS[L]}" for L in o["objects"]) or "none"
    means = " / ".join(f"{m:.1f}" for m in o["means"])
    verdict = "ordered" if o["means_ordered"] else "not ordered"
    return f"paper's order of ④ (raw < uGPIS < full model): objects {objects}; means {means} % {verdict}"


def format_failures(results: dict) -> str:
    """Why the tried grasps of each cell failed (table-trial reasons, or "dropped")."""
    lines = []
    for row in ROWS:
        for letter, object_id in OBJECTS.items():
            r = results.get((row, letter))
            if r and r.get("failures"):
                why = ", ".join(f"{k}: {v}" for k, v in sorted(r["failures"].items()))
                lines.append(f"- {row} {letter} {object_id}: {why}")
    return "\n".join(lines)


def parse_noise(values: list[str]) -> str | tuple[float, ...]:
    """A sensor model's name (one value) or POS_M NORMAL_DEG [MISS] as numbers, for ``noise``;
    anything else raises ``ValueError`` naming what is valid."""
    from fistd.envs.tactile_explore import SENSOR_MODELS

    if len(values) == 1 and values[0] in SENSOR_MODELS:
        return values[0]
    try:
        numbers = tuple(float(v) for v in values)
    except ValueError:
        numbers = ()
    if len(numbers) not in (2, 3):
        raise ValueError(
            "POS_M NORMAL_DEG [MISS] (two or three numbers) or a sensor model: "
            + ", ".join(sorted(SENSOR_MODELS))
        )
    return numbers


def main(argv: list[str] | None = None) -> int:
    """``fistd table2``: reproduces Table II and prints it beside the paper's numbers."""
    ap = argparse.ArgumentParser(prog="fistd table2", description=plain(__doc__))
    ap.add_argument(
        "--pokes",
        type=int,
        default=64,
        help="scripted actions per object: pokes (stroke steps with --policy strokes, pokes and rubs "
        "with --policy press) (default 64)",
    )
    ap.add_argument("--seed", type=int, default=0, help="episode and policy seed (default 0)")
    ap.add_argument("--trials", type=int, default=MAX_TRIALS, help="trials per cell (default 30)")
    ap.add_argument(
        "--table",
        action="store_true",
        help="the objects rest on a table and grasps are tried with the table trial (approach, close, "
        "lift, hold)",
    )
    ap.add_argument(
        "--plan-with-table",
        action="store_true",
        help="with --table: the planner drops grasps whose gripper would dip below the table on the way "
        "in (it knows its support plane), before column ①",
    )
    ap.add_argument(
        "--noise",
        nargs="+",
        metavar="X",
        help="POS_M NORMAL_DEG [MISS]: a noisy sensor (the env's contact_noise): the standard deviation "
        "of each contact coordinate (m) and of the normal's tilt (degrees), and the probability that a "
        "contact is missed; or a sensor model's name (insight: 0.4 mm, 5 degrees) (default: an exact "
        "sensor)",
    )
    ap.add_argument(
        "--policy",
        default="spread",
        choices=POLICIES,
        help="the scripted exploration policy (fistd.policies; default spread); strokes moves the probe "
        "(action_mode=move) and --pokes counts its steps; press (human-like) pokes a few regions and "
        "rubs around each",
    )
    ap.add_argument(
        "--movable",
        action="store_true",
        help="with --table: each touch pushes the object (the env's movable=True), so that its cloud is "
        "inconsistent; the grasps are tried at its final pose",
    )
    ap.add_argument(
        "--trial",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter of column ③'s trial (fistd.grasp.trial; repeatable), e.g. friction=0.3 "
        "or max_torque=1",
    )
    ap.add_argument(
        "--ugpis-sheet",
        default="both",
        choices=("both", "void"),
        help="the uGPIS surface row (2) plans on: the whole shell, as Section III-B extracts it (both, "
        "default), or its sheet facing the sensed free space (void, the env's grasp path)",
    )
    ap.add_argument("--out", help="also write the markdown table to this file")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    if args.pokes < 1 or args.trials < 1:
        ap.error("--pokes and --trials must be at least 1")
    if args.plan_with_table and not args.table:
        ap.error("--plan-with-table needs --table")
    if args.movable and not args.table:
        ap.error("--movable needs --table")
    from fistd.grasp import _key_value, check_trial_params

    try:
        trial_params = dict(_key_value(s) for s in args.trial)
        check_trial_params(trial_params, table=args.table)
    except ValueError as e:
        ap.error(str(e))
    if args.noise is not None:
        try:
            args.noise = parse_noise(args.noise)
        except ValueError as e:
            ap.error(f"--noise takes {e}")
    t0 = time.perf_counter()
    try:
        results = run(
            args.pokes,
            args.seed,
            args.trials,
            progress=not args.no_progress,
            table=args.table,
            plan_with_table=args.plan_with_table,
            noise=args.noise,
            policy=args.policy,
            movable=args.movable,
            trial_params=trial_params,
            ugpis_sheet=args.ugpis_sheet,
        )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    table = format_table(results)
    print(table)
    failures = format_failures(results)
    if failures:
        print("\nfailed trials of ③ by reason:\n" + failures)
    if ordering(results)["means"]:  # every cell known (no pending uGPIS row)
        print("\n" + format_ordering(results))
    kind = "table trial, objects resting on a table" if args.table else "today's trial"
    if args.plan_with_table:
        kind += ", planner knows the table"
    if args.movable:
        kind += ", movable objects"
    if args.noise is not None:
        kind += ", contact noise " + (
            args.noise if isinstance(args.noise, str) else " / ".join(f"{v:g}" for v in args.noise)
        )
    if trial_params:
        kind += ", trial " + " ".join(args.trial)
    if args.ugpis_sheet != "both":
        kind += ", uGPIS sheet facing the void"
    actions = f"{args.pokes} pokes" if args.policy == "spread" else f"{args.pokes} {args.policy} actions"
    print(f"\n{kind}; {actions}, seed {args.seed}, {time.perf_counter() - t0:.0f} s")
    if results.get((ROWS[1], "A"), 0) is None:
        print("row (2) is pending uGPIS (fistd.surface.UGPIS is not available)")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(table + "\n" + (f"\nfailed trials of ③ by reason:\n{failures}\n" if failures else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
