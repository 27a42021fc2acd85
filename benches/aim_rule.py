"""Hand-written aim rules for spread pokes, paired with spread pokes on the same sides: what the
``--aim`` agent (``fistd.agents.aim``) could learn, written down.

Both rules keep ``SpreadPokes``' schedule and choose only each poke's aim:

- ``rescue``: through the contacts' centroid only when the contacts so far plus the pokes left, at
  the hit rate so far, would stay under ``--need`` contacts (the raw-contact grasp planner needs
  10); otherwise through the centre, as spread does;
- ``after K`` (``--after``): the first K pokes through the centre, every later one through the
  contacts' centroid (what the trained aim agents do, docs/agents.md);
- ``check after K`` (``--check-after``, default three quarters of the budget): the first K pokes
  through the centre, every later one a check of the planned grasp's finger paths (the ``check``
  aim, ``fistd.agents.grasp_check``);
- ``check after K if G`` (``--check-if``, default ``024_bowl``): the same, but a later poke checks
  only while the classifier's most probable object (the env's ``observe_probabilities``
  observation) is one of G, and goes through the centre otherwise. The bowl is where the check
  gains grasps (docs/agents.md), so this is the check where it pays.

Each acts through ``SpreadAim`` with the harness's seed as its schedule stream, so every episode
has spread's sides and the difference is the aim alone. Prints the paired differences in
raw-contact grasp success and in top-1, and the objects whose grasp count changed.

    python benches/aim_rule.py                   # 16 touches, 480 episodes (~2 min on 2 cores)
    python benches/aim_rule.py --touches 32 --episodes 1440
    python benches/aim_rule.py --touches 32 --rules check-if --seed 2000096
"""

from __future__ import annotations

import argparse
from collections import Counter

import fistd  # noqa: F401
import numpy as np
from fistd.agents.aim import CENTRE, CHECK, CONTACTS, SpreadAim
from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference

SEED = 1_000_000  # the harness's held-out episodes


class RescueRule:
    """Aim at the contacts when the episode is on course for fewer than ``need`` contacts."""

    def __init__(self, touches: int, need: float) -> None:
        self.touches, self.need = touches, need
        self.reset()

    def reset(self) -> None:
        self.poked = 0

    def __call__(self, obs) -> int:
        hits, poked = int((obs["mask"] > 0.5).sum()), self.poked
        self.poked += 1
        if hits and poked and hits + (self.touches - poked) * hits / poked < self.need:
            return CONTACTS
        return CENTRE


class AfterRule:
    """The first ``k`` pokes through the centre, then every poke with ``aim`` (the contacts)."""

    def __init__(self, k: int, aim: int = CONTACTS) -> None:
        self.k, self.aim = k, aim
        self.reset()

    def reset(self) -> None:
        self.poked = 0

    def __call__(self, obs) -> int:
        self.poked += 1
        return self.aim if self.poked > self.k else CENTRE


class GatedCheckRule(AfterRule):
    """:class:`AfterRule` with the check aim, but only while the classifier's top-1 is one of
    ``objects``; the centre otherwise."""

    def __init__(self, k: int, objects: list[str]) -> None:
        from fistd.recognition import SUPPORT_SET

        unknown = sorted(set(objects) - set(SUPPORT_SET))
        if unknown:
            raise SystemExit(f"--check-if: {unknown} not in the support set; valid: {', '.join(SUPPORT_SET)}")
        self.classes = {list(SUPPORT_SET).index(o) for o in objects}
        super().__init__(k, CHECK)

    def __call__(self, obs) -> int:
        aim = super().__call__(obs)
        return aim if int(np.argmax(obs["probabilities"])) in self.classes else CENTRE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--touches", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=480)
    ap.add_argument("--need", type=float, default=11.0, help="rescue: contacts to reach (11)")
    ap.add_argument("--after", type=int, default=3, help="after K: pokes through the centre first (3)")
    ap.add_argument(
        "--check-after", type=int, default=None, help="check after K: centre pokes first (3/4 of --touches)"
    )
    ap.add_argument(
        "--check-if", default="024_bowl", help="check after K if G: comma-separated objects G (024_bowl)"
    )
    ap.add_argument(
        "--rules",
        default="rescue,after,check,check-if",
        help="which rules to run, comma-separated (rescue,after,check,check-if: all)",
    )
    ap.add_argument("--seed", type=int, default=SEED, help=f"first episode seed ({SEED:,}, the held-out set)")
    a = ap.parse_args()
    k = a.check_after if a.check_after is not None else (3 * a.touches) // 4
    gate = a.check_if.split(",")
    rules = {
        "rescue": (f"rescue (need {a.need:g})", RescueRule(a.touches, a.need), 2, {}),
        "after": (f"after {a.after}", AfterRule(a.after), 2, {}),
        "check": (f"check after {k}", AfterRule(k, CHECK), 3, {}),
        "check-if": (
            f"check after {k} if {a.check_if}",
            GatedCheckRule(k, gate),
            3,
            {"observe_probabilities": True},
        ),
    }
    chosen = a.rules.split(",")
    if not set(chosen) <= set(rules):
        ap.error(f"--rules: {sorted(set(chosen) - set(rules))} unknown; valid: {', '.join(rules)}")
    for name, rule, n_aims, env_kwargs in (rules[r] for r in chosen):
        print(name)

        def wrap(env, n_aims=n_aims):
            return SpreadAim(env, schedule_seed=a.seed, n_aims=n_aims)

        compare(LoadedPolicy(name, rule, rule.reset, env_kwargs, wrap=wrap), a.touches, a.episodes, a.seed)


def compare(policy: LoadedPolicy, t: int, n: int, seed: int = SEED) -> None:
    """Prints ``policy`` against spread pokes, paired, on raw-contact grasps and on top-1."""
    raw = {"grasp_source": "raw"}
    for reward, metric, overrides in (
        ({"grasp": 1.0}, "grasp_success", raw),
        ({"recognition": 1.0, "correct": 1.0}, "top1", None),
    ):
        ours = evaluate(policy, reward, t, n, seed=seed, env_overrides=overrides)
        spread = evaluate("spread", reward, t, n, seed=seed, env_overrides=overrides)
        d = paired_difference(ours, spread)
        s, o = spread["mean"], ours["mean"]
        print(
            f"  {metric}: spread {100 * s[metric]:.1f} %, rule {100 * o[metric]:.1f} %, "
            f"paired {100 * d['difference'][metric]:+.1f} ± {100 * d['ci95'][metric]:.1f} points "
            f"({n} episodes, {t} touches; contacts {s['contacts']:.2f} → {o['contacts']:.2f})"
        )
        if metric == "grasp_success":
            change: Counter = Counter()
            for x, y in zip(ours["per_episode"], spread["per_episode"], strict=True):
                change[x["object_id"]] += int(x[metric]) - int(y[metric])
            print("    grasps gained per object: " + ", ".join(f"{k} {v:+d}" for k, v in change.items() if v))


if __name__ == "__main__":
    main()
