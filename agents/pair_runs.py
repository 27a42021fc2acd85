"""Pair or pool evaluations saved by ``agents/evaluate.py --save-episodes``.

    python agents/pair_runs.py runs/a-0.json runs/a-1200.json
    python agents/pair_runs.py runs/a-0.json runs/a-1200.json --against runs/b-0.json runs/b-1200.json
    python agents/pair_runs.py runs/gated.json --against runs/plain-deferred.json --deferred-only

The files given first are one policy's shards on disjoint episodes (e.g. ``--seed 13000000`` and
``--seed 13001200``, run in two processes with ``RAYON_NUM_THREADS=1``) and are pooled into one
evaluation, its mean and 95 % half-width taken over every episode. The baseline is the files after
``--against``, pooled the same way, or, without it, the ``--against`` evaluation each file carries.
The two must hold the same episodes (seed and object); the difference is then taken episode by
episode, as ``evaluate.py --against`` takes it in one process, so shards pool exactly rather than
by combining their intervals. A policy that draws its own randomness (spread pokes' order, a
stochastic agent's actions) seeds it with a run's first seed and draws on across its episodes, so
its shards are other draws than one run's, on the same episodes. With ``--json`` the last line
of stdout is ``{"result", "baseline", "paired"}`` (means and intervals, as ``evaluate.py --json``
gives them). ``--deferred-only`` pairs only the episodes in which the runs' planner side student
deferred to its spread side (``--spread-classes``); the baseline is then typically the same student
without them, run on those episodes alone (``evaluate.py --episodes-of RUN --deferred-only``). In
every other episode the two act alike, so that is the whole of the difference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from evaluate import object_table, paired_line
from fistd.agents.evaluation import METRICS, mean_ci, paired_difference, pool_results, summary_line


def load_runs(paths: list[Path], embedded: bool = False) -> dict:
    """The evaluations saved in ``paths`` pooled into one; with ``embedded``, the ``against``
    evaluation saved in each file instead."""
    runs = []
    for p in paths:
        body = json.loads(Path(p).read_text())
        if embedded:
            if body.get("against") is None:
                raise ValueError(f"{p} holds no --against evaluation; give the baseline with --against FILE")
            body = body["against"]
        runs.append(body)
    return pool_results(runs)


def deferred_only(result: dict, baseline: dict) -> tuple[dict, dict]:
    """``result`` and ``baseline`` restricted to the episodes in which ``result``'s student
    deferred, their means and intervals recomputed."""
    keys = {(r["seed"], r["object_id"]) for r in result["per_episode"] if r.get("deferred", 0) > 0}
    if not keys:
        raise ValueError(f"{result['policy']} deferred in none of its episodes")

    def only(r):
        rows = [row for row in r["per_episode"] if (row["seed"], row["object_id"]) in keys]
        return pool_results([r | {"per_episode": rows}])

    return only(result), only(baseline)


def over_all(result: dict, baseline: dict, episodes: int) -> dict:
    """The paired difference of :func:`deferred_only`'s episodes taken over all ``episodes`` of
    the runs, the others counting 0 (the two policies act alike there): ``{"episodes",
    "difference": {metric}, "ci95": {metric}}``."""
    diff, ci = {}, {}
    pairs = list(zip(result["per_episode"], baseline["per_episode"], strict=True))
    alike = [0.0] * (episodes - len(pairs))
    for k in METRICS:
        if any(x[k] is None or y[k] is None for x, y in pairs):
            diff[k] = ci[k] = None
            continue
        diff[k], ci[k] = mean_ci([x[k] - y[k] for x, y in pairs] + alike)
    return {"episodes": episodes, "difference": diff, "ci95": ci}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="saved evaluations of one policy (pooled)")
    ap.add_argument(
        "--against",
        nargs="+",
        type=Path,
        default=None,
        help="saved evaluations of the baseline (pooled; default: the --against each run file holds)",
    )
    ap.add_argument(
        "--deferred-only",
        action="store_true",
        help="pair only the episodes in which the runs' planner side student deferred (its "
        "spread_classes), e.g. against a run of the same student without them on those episodes "
        "(evaluate.py --episodes-of RUN --deferred-only)",
    )
    ap.add_argument("--per-object", action="store_true", help="also print the shares per object")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    a = ap.parse_args(argv)
    try:
        result = load_runs(a.runs)
        baseline = load_runs(a.against) if a.against else load_runs(a.runs, embedded=True)
        everyone = result["episodes"]
        if a.deferred_only:
            result, baseline = deferred_only(result, baseline)
        paired = paired_difference(result, baseline)
    except (ValueError, KeyError, FileNotFoundError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if baseline["touches"] != result["touches"]:
        paired["against"] = f"{baseline['policy']} at {baseline['touches']} touches"
    print(summary_line(result))
    print(summary_line(baseline))
    print(paired_line(paired))
    if a.deferred_only:
        paired["over_all"] = over_all(result, baseline, everyone)
        d, h = paired["over_all"]["difference"]["top1"], paired["over_all"]["ci95"]["top1"]
        if d is not None:
            print(
                f"over all {everyone} episodes (alike where it did not defer): "
                f"top1 {100 * d:+.2f} ± {100 * h:.2f} points"
            )
    if a.per_object:
        print(object_table(result, baseline))
    if a.json:

        def brief(r):
            return {k: r[k] for k in ("policy", "reward", "touches", "episodes", "mean", "ci95")}

        print(json.dumps({"result": brief(result), "baseline": brief(baseline), "paired": paired}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
