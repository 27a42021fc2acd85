"""Pokes that check a planned grasp before it is tried: through where its open fingers will go.

A grasp planned on raw contacts (Alg. 2, ``grasp_source="raw"``) only knows the surface it was
touched on. Once an object has enough contacts, a common failure is an open finger running into
surface between the contacts that no poke met (the bowl, the large clamp; docs/agents.md).
:class:`FingerCheck` plans Alg. 2 on the contacts sensed so far and pokes along a candidate's
closing axis through each open finger, midway through its thickness, at half and 0.85 of its
length: where the finger will be when the gripper arrives. A contact there is surface the planner
had not seen, and the next plan avoids it; a miss is free space on the finger's path. Each poke
line is poked once per episode; the three best grasps of the current plan are checked in order,
so a plan that changes gets checked anew.

The geometry is the gripper's (``fistd._core.gripper_defaults``, the Taurus gripper of
``src/sim/gripper.rs``): the grasp frame's ``y`` is the closing axis, a finger hinges at
``(finger_length, ±pivot_half_separation, 0)`` and points along ``(-cos θ, ±sin θ, 0)`` at the
opening ``θ``.

    check = FingerCheck(env.unwrapped.workspace_radius)
    check.reset()                      # at every episode start
    action = check.poke(obs)           # a poke action, or None when nothing is left to check
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from fistd import _core
from fistd import grasp as fg
from fistd.policies import AIM_SHARE, _quat_matrix, poke_through

__all__ = ["FingerCheck", "finger_targets"]

#: Where along an open finger its path is poked, as shares of the finger's length from the pivot.
FINGER_SHARES = (0.5, 0.85)
#: How many of the current plan's best grasps are checked.
GRASPS_CHECKED = 3
#: The default gripper's finger length, pivot half-separation and finger thickness (m), read once.
_FINGER = tuple(
    _core.gripper_defaults()[k] for k in ("finger_length", "pivot_half_separation", "finger_thickness")
)


def finger_targets(grasp: fg.Grasp) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(side, target)`` pairs in world metres for ``grasp``: the closing axis pointing out of
    each finger (the side a poke comes from) and a point inside that finger, midway through its
    thickness, at each of :data:`FINGER_SHARES` of its length, with the fingers at the grasp's
    opening."""
    length, half, thick = _FINGER
    rot, origin = _quat_matrix(np.asarray(grasp.pose[3:])), np.asarray(grasp.pose[:3])
    c, s = math.cos(grasp.opening), math.sin(grasp.opening)
    for sign in (1.0, -1.0):
        along = np.array([-c, sign * s, 0.0])  # pivot → tip
        out = np.array([s, sign * c, 0.0])  # away from the pad, across the finger's thickness
        for share in FINGER_SHARES:
            p = np.array([length, sign * half, 0.0]) + along * (share * length) + out * (thick / 2)
            yield rot[:, 1] * sign, origin + rot @ p


class FingerCheck:
    """Poke targets on the open fingers' paths of the grasps planned on the contacts so far (module
    doc). ``workspace_radius`` (m) converts the observation's workspace units."""

    def __init__(self, workspace_radius: float) -> None:
        if not (math.isfinite(workspace_radius) and workspace_radius > 0):
            raise ValueError(
                f"workspace_radius must be a positive number of metres, got {workspace_radius!r}"
            )
        self.radius = float(workspace_radius)
        self.reset()

    def reset(self) -> None:
        """Forgets the targets already poked (every episode start)."""
        self.checked: set[tuple] = set()

    def poke(self, obs: dict[str, np.ndarray]) -> np.ndarray | None:
        """The poke action through the next unchecked finger target of the current plan's best
        grasps, or ``None`` when there is none: fewer contacts than detection takes, no grasp, every
        target poked already, or all out of the aim disc's reach."""
        m = np.asarray(obs["mask"]) > 0.5
        if m.sum() < _core.GRASP_MIN_POINTS:
            return None
        pts = np.asarray(obs["points"], np.float64)[m] * self.radius
        grasps = fg.detect(pts, np.asarray(obs["normals"], np.float64)[m])
        for g in grasps[:GRASPS_CHECKED]:
            for side, target in finger_targets(g):
                t = target / self.radius
                off = t - (t @ side) * side
                key = tuple(np.round(np.r_[side, off], 4))  # the poke line, to 0.1 ‰ of the workspace
                if key in self.checked or np.linalg.norm(off) > AIM_SHARE:  # beyond the aim disc
                    continue
                self.checked.add(key)
                return poke_through(side, off)
        return None
