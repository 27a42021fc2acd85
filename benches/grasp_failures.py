"""Why grasps planned on raw contacts fail: per support-set object, the grasp outcomes of spread
pokes on the evaluation harness's held-out episodes, with the trial's stated failure; and whether
poking in antipodal pairs (n/2 spread sides and their opposites) does better than spread pokes.

    python benches/grasp_failures.py                 # 16 touches, 240 episodes (~30 s on 2 cores)
"""

import argparse
from collections import Counter, defaultdict

import fistd  # noqa: F401
import numpy as np
from fistd.agents.evaluation import LoadedPolicy, evaluate
from fistd.policies import poke_action, spread_sides


class AntipodalPairs:
    """Spread pokes in pairs: side d, then -d, for n/2 spread sides (a randomly turned schedule)."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n, self.rng = n, np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        half = spread_sides(self.n // 2, self.rng)
        self.dirs = np.concatenate([[d, -d] for d in half])
        self.i = 0

    def __call__(self, obs=None) -> np.ndarray:
        a = poke_action(self.dirs[self.i % len(self.dirs)])
        self.i += 1
        return a


def failures(result: dict) -> None:
    """Per object, how many grasps held and why the others failed, from one evaluation's
    episodes (the same episodes its grasp success is the share of)."""
    per_object: dict[str, list] = defaultdict(list)
    for row in result["per_episode"]:
        per_object[row["object_id"]].append(row["grasp_failure"])
    total: Counter = Counter()
    for obj, reasons in per_object.items():
        failed = Counter(r for r in reasons if r is not None)
        total.update(failed)
        print(f"{obj:26s} {reasons.count(None):2d}/{len(reasons)}  {dict(failed)}")
    wins = sum(r is None for rs in per_object.values() for r in rs)
    print(
        f"{result['policy']}: {wins}/{result['episodes']} grasps hold; failures: {dict(total.most_common())}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--touches", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=240)
    a = ap.parse_args()
    pairs = AntipodalPairs(a.touches)
    for name, pol in [("spread", "spread"), ("antipodal pairs", LoadedPolicy("pairs", pairs, pairs.reset))]:
        r = evaluate(pol, {"grasp": 1.0}, a.touches, a.episodes, env_overrides={"grasp_source": "raw"})
        if name == "spread":
            failures(r)
        m, ci = r["mean"]["grasp_success"], r["ci95"]["grasp_success"]
        print(f"{name}: grasp success {100 * m:.1f} ± {100 * ci:.1f} % ({a.episodes} episodes)")


if __name__ == "__main__":
    main()
