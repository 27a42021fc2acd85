"""Three hand-made touch rules against spread pokes, on the evaluation harness's held-out episodes
(paired, the same episodes): do touches aimed by what the contacts show beat the even spread?

- ``centroid``: spread sides, each poke aimed through the centroid of the contacts so far instead
  of the workspace centre (thin objects offset from the centre are met more often);
- ``grasp-check``: 12 spread pokes, then 4 pokes through where the fingers of the current best
  raw-contact grasp (Alg. 2 on the contacts so far) would be, along the closing axis, so that a
  surface in the gripper's way is sensed and rejects that grasp at the next plan;
- ``ends``: 8 spread pokes, then pokes across the contacts' principal axis at its two ends (the
  spoon's bowl or the knife's blade, the parts that tell look-alikes apart).

    python benches/touch_heuristics.py                 # 16 touches, 240 episodes (~3 min on 2 cores)
"""

from __future__ import annotations

import argparse
import math

import fistd  # noqa: F401
import numpy as np
from fistd import grasp as fg
from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference
from fistd.policies import _quat_matrix, poke_action, poke_through, spread_sides

# The gripper's default geometry (src/sim/gripper.rs): finger length, pivot half-separation and
# finger thickness (m).
FINGER_LENGTH, PIVOT_HALF, FINGER_THICKNESS = 0.08, 0.025, 0.012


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
    def __init__(self, n: int, first: int = 12, seed: int = 0) -> None:
        super().__init__(n, seed)
        self.first = first

    def reset(self) -> None:
        super().reset()
        self.checked: set = set()

    def bind(self, env) -> None:
        self.radius = env.unwrapped.workspace_radius

    def _finger_pokes(self, g):
        """Pokes along the closing axis through each finger's middle and tip region (workspace
        units), the grasp frame's ``y`` (src/sim/gripper.rs)."""
        rot, origin = _quat_matrix(np.asarray(g.pose[3:])), np.asarray(g.pose[:3])
        for sign in (1, -1):
            for a in (0.5 * FINGER_LENGTH, 0.85 * FINGER_LENGTH):
                u = np.array([-math.cos(g.opening), sign * math.sin(g.opening), 0.0])
                out = np.array([math.sin(g.opening), sign * math.cos(g.opening), 0.0])
                p = np.array([FINGER_LENGTH, sign * PIVOT_HALF, 0.0]) + u * a + out * FINGER_THICKNESS / 2
                yield rot[:, 1] * sign, (origin + rot @ p) / self.radius

    def __call__(self, obs):
        m = obs["mask"] > 0.5
        if self.i >= self.first and m.sum() >= 10:
            grasps = fg.detect(obs["points"][m].astype(float) * self.radius, obs["normals"][m].astype(float))
            for g in grasps[:3]:
                for k, (side, target) in enumerate(self._finger_pokes(g)):
                    key = (tuple(np.round(g.pose, 4)), k)
                    if key in self.checked or np.linalg.norm(target - (target @ side) * side) > 0.8:
                        continue
                    self.checked.add(key)
                    self.i += 1
                    return _across(side, target)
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

        def loaded(policy, name=name):  # a fresh policy (seed 0) for each evaluation
            return LoadedPolicy(name, policy, policy.reset, bind=getattr(policy, "bind", None))

        rec = paired_difference(evaluate(loaded(make(t)), {"recognition": 1.0}, t, n), spread_r)
        gr = paired_difference(evaluate(loaded(make(t)), {"grasp": 1.0}, t, n, env_overrides=raw), spread_g)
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
