"""A grid of Table II runs (``fistd table2``) over settings and seeds, and whether each run has ④ in
the paper's order, raw < uGPIS < full model (``fistd.table2.ordering``).

Every combination of ``--frictions`` (the trial's pad friction, column ③), ``--policies``,
``--noises`` (``none`` for an exact sensor, a sensor model's name, or ``POS_M,NORMAL_DEG[,MISS]``),
``--pokes`` and ``--seeds`` is one ``fistd.table2.run``; the fixed options (``--table``,
``--plan-with-table``, ``--movable``, ``--ugpis-sheet``) apply to all. Prints one markdown row per
run (④ per object, A mug / B scissors / C screwdriver, and the mean), then per setting the seeds
that order each object and the means, and totals. ``--jsonl PATH`` also writes every run's cells.

    python benches/table2_grid.py --table --plan-with-table --ugpis-sheet void \\
        --frictions 1.0 0.5 0.4 0.3 --policies spread press one-side --noises none insight \\
        --seeds 0 1 2                                  # 72 runs, 568 s on 2 cores
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

from fistd import table2
from fistd.policies import POLICIES


def noise_arg(text: str) -> str | tuple[float, ...] | None:
    """``none``, or :func:`fistd.table2.parse_noise`'s values joined by commas."""
    if text == "none":
        return None
    try:
        return table2.parse_noise(text.split(","))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"noise {text!r}: none, or comma-separated {e}") from None


def percent(results: dict, row: str) -> str:
    """④ of one row, per object and the mean, in percent."""
    if any(results[(row, letter)] is None for letter in table2.OBJECTS):
        return "pending uGPIS"
    values = [100.0 * results[(row, letter)]["overall"] for letter in table2.OBJECTS]
    return " / ".join(f"{v:.1f}" for v in values) + f" ({sum(values) / len(values):.1f})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--frictions", type=float, nargs="+", default=[1.0], help="trial pad friction (1.0: default)"
    )
    ap.add_argument("--policies", nargs="+", default=["spread"], choices=POLICIES)
    ap.add_argument("--noises", type=noise_arg, nargs="+", default=[None])
    ap.add_argument("--pokes", type=int, nargs="+", default=[64])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--plan-with-table", action="store_true")
    ap.add_argument("--movable", action="store_true")
    ap.add_argument("--ugpis-sheet", default="both", choices=("both", "void"))
    ap.add_argument("--jsonl", help="also write each run's cells and ordering here, one JSON line per run")
    args = ap.parse_args(argv)
    if args.plan_with_table and not args.table or args.movable and not args.table:
        ap.error("--plan-with-table and --movable need --table")
    if min(args.frictions) <= 0 or min(args.pokes) < 1:
        ap.error("--frictions must be positive and --pokes at least 1")
    out = open(args.jsonl, "w", encoding="utf-8") if args.jsonl else None
    print(
        "| pokes | friction | policy | noise | seed | ④ raw | ④ uGPIS | ④ full model | ordered "
        "| means ordered |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    settings: dict[tuple, list[dict]] = {}
    start = time.perf_counter()
    for pokes, friction, policy, noise, seed in itertools.product(
        args.pokes, args.frictions, args.policies, args.noises, args.seeds
    ):
        results = table2.run(
            pokes,
            seed,
            progress=False,
            table=args.table,
            plan_with_table=args.plan_with_table,
            noise=noise,
            policy=policy,
            movable=args.movable,
            trial_params=None if friction == 1.0 else {"friction": friction},
            ugpis_sheet=args.ugpis_sheet,
        )
        order = table2.ordering(results)
        noise_name = noise if isinstance(noise, str) else ",".join(map(str, noise or ())) or "none"
        setting = (pokes, friction, policy, noise_name)
        settings.setdefault(setting, []).append({"seed": seed, **order})
        cols = " | ".join(percent(results, row) for row in table2.ROWS)
        ordered = ", ".join(order["objects"]) or "none"
        print(
            f"| {pokes} | {friction:g} | {policy} | {noise_name} | {seed} | {cols} | {ordered} "
            f"| {'yes' if order['means_ordered'] else 'no'} |",
            flush=True,
        )
        if out:
            cells = {
                f"{row}|{letter}": results[(row, letter)] for row in table2.ROWS for letter in table2.OBJECTS
            }
            keys = ("pokes", "friction", "policy", "noise")
            record = dict(zip(keys, setting, strict=True), seed=seed, **order, cells=cells)
            out.write(json.dumps(record) + "\n")
            out.flush()
    print(
        f"\nper setting, over its {len(args.seeds)} seeds: the mean of ④'s per-run means (raw / uGPIS / "
        "full model), in how many seeds each object and the means are ordered, and the seeds that "
        "order all three objects"
    )
    print(
        "| pokes | friction | policy | noise | mean ④ raw / uGPIS / full model | A / B / C ordered "
        "| means ordered | all three |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for setting, runs in settings.items():
        complete = all(r["means"] for r in runs)
        avg = (
            " / ".join(f"{sum(r['means'][i] for r in runs) / len(runs):.1f}" for i in range(3))
            if complete
            else "-"
        )
        per_object = " / ".join(str(sum(letter in r["objects"] for r in runs)) for letter in table2.OBJECTS)
        means = sum(r["means_ordered"] for r in runs)
        every = ", ".join(str(r["seed"]) for r in runs if len(r["objects"]) == len(table2.OBJECTS))
        pokes, friction, policy, noise_name = setting
        print(
            f"| {pokes} | {friction:g} | {policy} | {noise_name} | {avg} | {per_object} | {means} "
            f"| {every or 'none'} |"
        )
    runs = [r for rs in settings.values() for r in rs]
    counts = " / ".join(str(sum(len(r["objects"]) == k for r in runs)) for k in range(4))
    above = sum(bool(r["means"]) and r["means"][1] > r["means"][0] for r in runs)
    print(
        f"\n{len(runs)} runs, {time.perf_counter() - start:.0f} s: 0 / 1 / 2 / 3 objects ordered in "
        f"{counts} runs; means ordered in {sum(r['means_ordered'] for r in runs)}; uGPIS's mean above "
        f"raw's in {above}"
    )
    if out:
        out.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
