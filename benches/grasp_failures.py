"""Why grasps planned on raw contacts fail: per support-set object, the grasp outcomes of spread
pokes on the evaluation harness's held-out episodes, with the trial's stated failure; and whether
poking in antipodal pairs (n/2 spread sides and their opposites) does better than spread pokes.

    python benches/grasp_failures.py                 # 16 touches, 240 episodes (~30 s on 2 cores)
"""

import argparse
from collections import Counter, defaultdict

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
from fistd.agents.evaluation import LoadedPolicy, evaluate
from fistd.policies import SpreadPokes, poke_action, spread_sides
from fistd.recognition.recognizer import SUPPORT_SET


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


def failures(touches: int, episodes: int) -> None:
    env = gym.make(
        "fistd/TactileExplore-v0",
        objects=list(SUPPORT_SET),
        reward={"grasp": 1.0},
        grasp_source="raw",
        max_touches=touches,
        observe_variance=False,
    )
    policy = SpreadPokes(touches, seed=0)
    per_object: dict[str, list] = defaultdict(list)
    for i in range(episodes):
        obs, info = env.reset(seed=1_000_000 + i, options={"object_id": SUPPORT_SET[i % len(SUPPORT_SET)]})
        policy.reset()
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            done = term or trunc
        attempt = info["grasp_attempt"]
        per_object[info["object_id"]].append((attempt["success"], attempt["failure"]))
    total: Counter = Counter()
    for obj, rows in per_object.items():
        reasons = Counter(f for ok, f in rows if not ok and f)
        total.update(reasons)
        print(f"{obj:26s} {sum(ok for ok, _ in rows):2d}/{len(rows)}  {dict(reasons)}")
    wins = sum(ok for rows in per_object.values() for ok, _ in rows)
    print(f"spread: {wins}/{episodes} grasps hold; failures: {dict(total.most_common())}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--touches", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=240)
    a = ap.parse_args()
    failures(a.touches, a.episodes)
    pairs = AntipodalPairs(a.touches)
    for name, pol in [("spread", "spread"), ("antipodal pairs", LoadedPolicy("pairs", pairs, pairs.reset))]:
        r = evaluate(pol, {"grasp": 1.0}, a.touches, a.episodes, env_overrides={"grasp_source": "raw"})
        m, ci = r["mean"]["grasp_success"], r["ci95"]["grasp_success"]
        print(f"{name}: grasp success {100 * m:.1f} ± {100 * ci:.1f} % ({a.episodes} episodes)")


if __name__ == "__main__":
    main()
