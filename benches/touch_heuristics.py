"""Three hand-made touch rules against spread pokes, on the evaluation harness's held-out episodes
(paired, the same episodes): do touches aimed by what the contacts show beat the even spread?

- ``centroid``: spread sides, each poke aimed through the centroid of the contacts so far instead
  of the workspace centre (thin objects offset from the centre are met more often);
- ``grasp-check``: 12 spread pokes, then 4 pokes through where the fingers of the current best
  raw-contact grasps (Alg. 2 on the contacts so far) would be, along the closing axis
  (``fistd.agents.grasp_check``), so that a surface in the gripper's way is sensed and rejects that
  grasp at the next plan;
- ``ends``: 8 spread pokes, then pokes across the contacts' principal axis at its two ends (the
  spoon's bowl or the knife's blade, the parts that tell look-alikes apart).

    python benches/touch_heuristics.py                 # 16 touches, 240 episodes (~3 min on 2 cores)
"""

from __future__ import annotations

import argparse

import fistd  # noqa: F401
import numpy as np
from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference
from fistd.agents.grasp_check import FingerCheck
from fistd.policies import poke_action, poke_through, spread_sides

#: The harness's first held-out episode seed; each rule's schedules come from the stream spread
#: pokes draw from it, so a rule and spread pokes share every episode's sides.
SEED = 1_000_000


def _across(side: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The poke from ``side`` whose line passes ``target`` (workspace units), the offset capped."""
    off = target - (target @ side) * side
    n = np.linalg.norm(off)
    return poke_through(side, off * (0.8 / n) if n > 0.8 else off)


class _Spread:
    def __init__(self, n: int, seed: int = 0) -> None:
        self.n, self.rng = n, np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        self.dirs, self.i = spread_sides(self.n, self.rng), 0

    def _next_side(self) -> np.ndarray:
        d = self.dirs[self.i % self.n]
        self.i += 1
        return d


class Centroid(_Spread):
    def __call__(self, obs):
        d = self._next_side()
        m = obs["mask"] > 0.5
        return _across(d, obs["points"][m].astype(float).mean(0)) if m.any() else poke_action(d)


class GraspCheck(_Spread):
    """``first`` spread pokes, then checks of the planned grasp's finger paths
    (``fistd.agents.grasp_check.FingerCheck``), spread pokes again when nothing is left to check."""

    def __init__(self, n: int, first: int = 12, seed: int = 0) -> None:
        self.check: FingerCheck | None = None  # bound to the env's workspace (bind)
        super().__init__(n, seed)
        self.first = first

    def reset(self) -> None:
        super().reset()
        if self.check is not None:
            self.check.reset()

    def bind(self, env) -> None:
        self.check = FingerCheck(env.unwrapped.workspace_radius)

    def __call__(self, obs):
        if self.i >= self.first and (a := self.check.poke(obs)) is not None:
            self.i += 1
            return a
        return poke_action(self._next_side())


class Ends(_Spread):
    def __init__(self, n: int, first: int = 8, reach: float = 0.8, seed: int = 0) -> None:
        super().__init__(n, seed)
        self.first, self.reach = first, reach

    def __call__(self, obs):
        k = self.i - self.first
        d = self._next_side()
        m = obs["mask"] > 0.5
        if k < 0 or m.sum() < 4:
            return poke_action(d)
        p = obs["points"][m].astype(float)
        c = p.mean(0)
        axis = np.linalg.eigh(np.cov((p - c).T))[1][:, -1]
        t = (p - c) @ axis
        end = c + axis * self.reach * (t.max() if k % 2 == 0 else t.min())
        side = d - (d @ axis) * axis
        if np.linalg.norm(side) < 1e-3:
            return poke_action(d)
        return _across(side / np.linalg.norm(side), end)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--touches", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=240)
    a = ap.parse_args()
    t, n = a.touches, a.episodes
    raw = {"grasp_source": "raw"}
    spread_r = evaluate("spread", {"recognition": 1.0}, t, n)
    spread_g = evaluate("spread", {"grasp": 1.0}, t, n, env_overrides=raw)
    for name, make in [("centroid", Centroid), ("grasp-check", GraspCheck), ("ends", Ends)]:

        def loaded(policy, name=name):  # a fresh policy for each evaluation
            return LoadedPolicy(name, policy, policy.reset, bind=getattr(policy, "bind", None))

        rec = paired_difference(evaluate(loaded(make(t, seed=SEED)), {"recognition": 1.0}, t, n), spread_r)
        gr = paired_difference(
            evaluate(loaded(make(t, seed=SEED)), {"grasp": 1.0}, t, n, env_overrides=raw), spread_g
        )
        print(
            f"{name}: top-1 {100 * rec['difference']['top1']:+.1f} ± {100 * rec['ci95']['top1']:.1f} points, "
            f"grasp success (raw) {100 * gr['difference']['grasp_success']:+.1f} ± "
            f"{100 * gr['ci95']['grasp_success']:.1f} points, contacts "
            f"{rec['difference']['contacts']:+.2f} against spread ({n} episodes, {t} touches)"
        )
    print(
        f"spread: top-1 {100 * spread_r['mean']['top1']:.1f} %, grasp success (raw) "
        f"{100 * spread_g['mean']['grasp_success']:.1f} %"
    )


if __name__ == "__main__":
    main()
