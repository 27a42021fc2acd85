"""Evaluate a policy — scripted or trained — on the FIST-D rewards, with the same episodes for all.

    python agents/evaluate.py --policy spread --reward recognition --touches 32 --episodes 72 --json
    python agents/evaluate.py --policy trained:recognition --touches 16 --episodes 72
    python agents/evaluate.py --policy random --reward grasp --curve 8 16 32 --out results/random
    python agents/evaluate.py --policy rllib:agents/runs/rllib-ppo-recognition-s0 --touches 16
    python agents/evaluate.py --policy disambiguate --touches 16 --episodes 480 --posterior
    python agents/evaluate.py --policy trained:recognition-sides --against spread --touches 16 --episodes 480

Episodes cycle through the objects (default: the 24 of the support set) with seeds S, S+1, ...
With --json the last line of stdout is one JSON object: {"policy", "reward", "touches", "episodes",
"mean": {"top1", "top5", "confidence", "grasp_success", "coverage", "contacts", "touches_used",
"return", "top1_posterior"}, "ci95": {same keys}} (shares in [0, 1]; null where a quantity does not
apply; top1_posterior only with --posterior).
--against Q also evaluates policy Q on the same episodes and prints the paired difference (policy
minus Q, per episode, with its 95 % half-width); with --json the object gains "paired":
{"against", "difference": {metric}, "ci95": {metric}}.
--save-episodes PATH writes every episode's row (and --against's) as JSON; agents/pair_runs.py pools
such runs (shards of one range run in separate processes) and pairs them, and --episodes-of PATH
runs the episodes of a saved run again (--deferred-only: those in which its student deferred).
--curve T1 T2 ... evaluates every budget and writes <out>.csv and <out>.png (accuracy and grasp
success against touches).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("FISTD_CHECKPOINTS", str(Path(__file__).resolve().parent / "checkpoints"))

from fistd.agents.evaluation import (  # noqa: E402
    METRICS,
    OBJECT_METRICS,
    SCRIPTED,
    by_object,
    evaluate,
    paired_difference,
    summary_line,
)
from fistd.recognition.recognizer import SUPPORT_SET  # noqa: E402


def write_curve(results: list[dict], out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.with_suffix(".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "policy",
                "touches",
                "episodes",
                *[f"{k}_mean" for k in METRICS],
                *[f"{k}_ci95" for k in METRICS],
            ]
        )
        for r in results:
            w.writerow(
                [
                    r["policy"],
                    r["touches"],
                    r["episodes"],
                    *[r["mean"][k] for k in METRICS],
                    *[r["ci95"][k] for k in METRICS],
                ]
            )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["touches"] for r in results]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for key, label in [("top1", "top-1"), ("top5", "top-5"), ("grasp_success", "grasp success")]:
        y = [r["mean"][key] for r in results]
        if all(v is not None for v in y):
            e = [r["ci95"][key] or 0.0 for r in results]
            ax.errorbar(
                x, [100 * v for v in y], yerr=[100 * v for v in e], marker="o", capsize=3, label=label
            )
    ax.set_xscale("log", base=2)
    ax.set_xlabel("touches")
    ax.set_ylabel("%")
    ax.set_title(results[0]["policy"])
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    plt.close(fig)


def save_episodes(path: Path, result: dict, baseline: dict | None = None) -> None:
    """Writes an evaluation's per-episode rows as JSON: ``{"policy", "reward", "touches",
    "episodes", "per_episode", "against": (the same of the baseline, or null)}``."""

    def keep(r):
        return {k: r[k] for k in ("policy", "reward", "touches", "episodes", "per_episode")}

    path.parent.mkdir(parents=True, exist_ok=True)
    body = keep(result) | {"against": keep(baseline) if baseline is not None else None}
    path.write_text(json.dumps(body) + "\n")


def read_episodes(path: Path, deferred_only: bool = False) -> list[tuple[int, str]]:
    """The ``(seed, object_id)`` of every episode of a run saved by :func:`save_episodes`, or
    only of those in which its planner side student deferred (``deferred`` > 0)."""
    try:
        rows = json.loads(Path(path).read_text())["per_episode"]
    except (KeyError, TypeError, json.JSONDecodeError):
        raise ValueError(f"{path} is not a run saved by --save-episodes") from None
    if deferred_only and not any("deferred" in r for r in rows):
        raise ValueError(
            f"{path} is not a planner side student's run: its episodes record no deferred states"
        )
    keep = [
        (int(r["seed"]), str(r["object_id"])) for r in rows if not deferred_only or r.get("deferred", 0) > 0
    ]
    if not keep:
        raise ValueError(f"{path} holds no episode to run (with --deferred-only: none deferred)")
    return keep


def parse_registration_params(items: list[str]) -> dict:
    """``["translations=6", "scale_range=[0.9,1.1]"]`` as keywords, each value read as JSON (a
    number, ``true``/``false`` or a list); the names are checked where the policy is built."""
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--registration-params takes NAME=VALUE pairs, got {item!r}")
        try:
            params[name] = json.loads(value)
        except json.JSONDecodeError:
            why = f"{value!r} is not a number, true/false or a list"
            raise ValueError(f"--registration-params {name}: {why}") from None
    return params


def paired_line(paired: dict) -> str:
    """The paired differences that apply, in points for shares: ``top1 +1.2 ± 2.3 points``."""
    parts = []
    for k, d in paired["difference"].items():
        if d is None or k == "touches_used":
            continue
        ci = paired["ci95"][k]
        share = k in ("top1", "top5", "grasp_success", "coverage", "top1_posterior")
        scale, unit = (100.0, " points") if share else (1.0, "")
        parts.append(f"{k} {scale * d:+.2f} ± {scale * (ci or 0.0):.2f}{unit}")
    return f"paired, minus {paired['against']}: " + ", ".join(parts)


def object_table(result: dict, baseline: dict | None = None) -> str:
    """Per object, the policy's shares (in %) and, against a baseline, its and the difference;
    sorted by the top-1 difference (largest loss first), else by the policy's top-1."""
    mine = by_object(result)
    theirs = by_object(baseline) if baseline is not None else None
    keys = [k for k in OBJECT_METRICS if any(v[k] is not None for v in mine.values())]
    head = ["object", "episodes", *keys]
    if theirs is not None:
        head += [f"{k} ({baseline['policy']})" for k in keys] + [f"{k} difference" for k in keys]

    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f}"

    def diff(obj, k):
        a, b = mine[obj][k], theirs[obj][k]
        return None if a is None or b is None else a - b

    order = sorted(
        mine, key=lambda o: (diff(o, "top1") or 0.0) if theirs is not None else (mine[o]["top1"] or 0.0)
    )

    def confused(table, obj):
        c = table[obj]
        return "-" if c["confused_with"] is None else f"{c['confused_with']} {100 * c['confused_share']:.0f}"

    head.append("named instead (%)")
    if theirs is not None:
        head.append(f"named instead ({baseline['policy']})")
    lines = ["\t".join(head)]
    for obj in order:
        row = [obj, str(mine[obj]["episodes"])] + [pct(mine[obj][k]) for k in keys]
        if theirs is not None:
            row += [pct(theirs[obj][k]) for k in keys]
            row += ["n/a" if diff(obj, k) is None else f"{100 * diff(obj, k):+.1f}" for k in keys]
        row.append(confused(mine, obj))
        if theirs is not None:
            row.append(confused(theirs, obj))
        lines.append("\t".join(row))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--policy",
        required=True,
        help=f"{', '.join(SCRIPTED)}, trained:<name>, a .zip (SB3), a .pt (a planner student) "
        "or rllib:<checkpoint dir>",
    )
    ap.add_argument(
        "--reward", default="recognition", help='a reward name, or weighted: "recognition=1,correct=1"'
    )
    ap.add_argument("--touches", type=int, default=32, help="touch budget per episode (default 32)")
    ap.add_argument(
        "--episodes", type=int, default=72, help="episodes (default 72: 3 per support-set object)"
    )
    ap.add_argument("--seed", type=int, default=1_000_000, help="seed of the first episode (default 1000000)")
    ap.add_argument(
        "--objects",
        nargs="+",
        default=list(SUPPORT_SET),
        help="object ids (default: the support set); with others (novel objects) the classifier's "
        "metrics are null",
    )
    ap.add_argument(
        "--curve", nargs="+", type=int, default=None, help="evaluate these budgets; write --out .csv/.png"
    )
    ap.add_argument("--out", type=Path, default=Path("results/curve"), help="stem of the --curve files")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    ap.add_argument("--stochastic", action="store_true", help="sample a trained policy's actions (seeded)")
    ap.add_argument(
        "--grasp-source",
        choices=["ugpis", "raw", "model"],
        default=None,
        help="what the grasp reward plans on (default: the policy's training env, else the env's ugpis)",
    )
    ap.add_argument(
        "--posterior",
        action="store_true",
        help="also score top1_posterior: fistd.Recognizer.hypotheses (classifier and registration) "
        "on the final cloud",
    )
    ap.add_argument(
        "--against",
        default=None,
        metavar="Q",
        help="also evaluate policy Q on the same episodes and report the paired difference",
    )
    ap.add_argument(
        "--against-touches",
        type=int,
        default=None,
        metavar="T",
        help="evaluate --against Q with T touches instead of --touches (the recognition goal: an "
        "agent at 16 against spread at 32)",
    )
    ap.add_argument(
        "--sides",
        type=int,
        default=None,
        metavar="N",
        help="the side lattice of lookahead-sides or of a planner side student (default: 32, or the "
        "student's own); not applied to --against",
    )
    ap.add_argument(
        "--registration-params",
        nargs="+",
        default=None,
        metavar="NAME=VALUE",
        help="a planner student's registration search settings (RegistrationTargets keywords, e.g. "
        "translations=6), over its sidecar's; not applied to --against",
    )
    ap.add_argument(
        "--spread-classes",
        nargs="*",
        default=None,
        metavar="ID",
        help="a planner side student defers to its spread side at states whose heaviest hypothesis is "
        "one of these support-set objects, instead of its sidecar's (none given: trust it everywhere); "
        "not applied to --against",
    )
    ap.add_argument(
        "--save-episodes",
        type=Path,
        default=None,
        metavar="PATH",
        help="write every episode's row (of the policy, and of --against) to PATH as JSON, for "
        "agents/pair_runs.py to pair or pool with other runs",
    )
    ap.add_argument(
        "--episodes-of",
        type=Path,
        default=None,
        metavar="PATH",
        help="run the episodes (seed and object) of a run saved with --save-episodes instead of "
        "--episodes from --seed",
    )
    ap.add_argument(
        "--deferred-only",
        action="store_true",
        help="with --episodes-of: only the episodes in which its planner side student deferred",
    )
    ap.add_argument(
        "--per-object",
        action="store_true",
        help="also print the shares per object (tab-separated; with --against, its and the difference)",
    )
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.against_touches is not None and a.against is None:
        ap.error("--against-touches needs --against Q")
    if a.against is not None and a.curve:
        ap.error("--against compares at one budget (--touches); it cannot be combined with --curve")

    if a.deferred_only and a.episodes_of is None:
        ap.error("--deferred-only needs --episodes-of PATH")
    try:
        params = parse_registration_params(a.registration_params or [])
        episode_list = read_episodes(a.episodes_of, a.deferred_only) if a.episodes_of else None
    except (ValueError, OSError) as e:
        ap.error(str(e))
    if episode_list is not None:
        a.seed = episode_list[0][0]  # the policies' own seeds, as for a run from there

    def run(
        policy: str, touches: int, sides: int | None = None, registration_params=None, spread_classes=None
    ) -> dict:
        return evaluate(
            policy,
            a.reward,
            touches,
            a.episodes,
            a.seed,
            a.objects,
            progress=not a.no_progress,
            deterministic=not a.stochastic,
            posterior=a.posterior,
            env_overrides={"grasp_source": a.grasp_source} if a.grasp_source else None,
            sides=sides,
            registration_params=registration_params,
            spread_classes=spread_classes,
            episode_list=episode_list,
        )

    try:
        results = [run(a.policy, t, a.sides, params, a.spread_classes) for t in a.curve or [a.touches]]
        paired = None
        if a.against is not None:  # the same episodes, so the difference can be taken per episode
            baseline = run(a.against, a.against_touches or a.touches)
            paired = paired_difference(results[-1], baseline)
            if baseline["touches"] != results[-1]["touches"]:
                paired["against"] = f"{baseline['policy']} at {baseline['touches']} touches"
    except KeyError as e:  # str(KeyError) quotes its message
        print(f"error: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in results:
        print(summary_line(r))
    if paired is not None:
        print(summary_line(baseline))
        print(paired_line(paired))
    if a.per_object:
        print(object_table(results[-1], baseline if paired is not None else None))
    if a.save_episodes is not None:
        save_episodes(a.save_episodes, results[-1], baseline if paired is not None else None)
        print(f"wrote {a.save_episodes}")
    if a.curve:
        write_curve(results, a.out)
        print(f"wrote {a.out.with_suffix('.csv')} and {a.out.with_suffix('.png')}")
    if a.json:
        r = results[-1]
        out = {k: r[k] for k in ("policy", "reward", "touches", "episodes", "mean", "ci95")}
        if paired is not None:
            out["paired"] = paired
        if a.per_object:
            out["per_object"] = by_object(r)
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
