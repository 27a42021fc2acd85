"""Grasp detection (Alg. 2) and grasp trials for the Taurus two-finger gripper (FIST-D, Section III-C).

The grasp frame (Fig. 4(a)): origin at the grasp centre between the fingertips; ``x`` points from the
fingers back to the palm (along the outward surface normal at the interest point, the gripper
approaches along ``-x``); the fingers close along ``y``; ``z = x × y`` is the pivot axis. ``opening``
is each finger's angle outwards from parallel, ``roll`` the rotation about ``x`` from the Darboux
frame, ``depth`` the distance of the grasp centre below the interest point.

Poses are 7 floats ``(x, y, z, qx, qy, qz, qw)`` in world metres, quaternions scalar-last.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fistd import _core
from fistd import objects as _objects
from fistd._core import Grasp, TrialResult

__all__ = ["Grasp", "TrialResult", "collides", "detect", "model_cloud", "trial"]


def _mesh(obj: str | _objects.Mesh) -> _objects.Mesh:
    return _objects.load(obj) if isinstance(obj, str) else obj


def _pose(pose: Sequence[float] | np.ndarray) -> list[float]:
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.shape != (7,):
        raise ValueError(f"a pose has 7 numbers (x, y, z, qx, qy, qz, qw), got shape {p.shape}")
    return p.tolist()


def detect(
    points: np.ndarray,
    normals: np.ndarray,
    com: Sequence[float] | np.ndarray | None = None,
    **params: Any,
) -> list[Grasp]:
    """Detects grasps on ``(N, 3)`` points with unit outward ``normals`` (world metres), best score first.

    With ``com`` (the centre of mass, world) the soft contact and mass distribution criteria apply.
    ``params`` override the paper's defaults: ``n_interest`` (128), ``rolls``, ``openings``, ``depths``,
    ``min_score`` (0.5), ``max_angle`` (π/3), ``collision_margin`` (0.002 m), ``contact_patch``
    (0.003 m), ``frame_radius`` (0.01 m), ``min_normal_agreement`` (0.95),
    ``soft_contact_distance`` (0.05 m), ``soft_contact_angle`` (π/3), ``max_volume_ratio`` (3),
    ``gravity`` and the gripper dimensions (``finger_length`` ...). Bad input raises ``ValueError``.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = np.ascontiguousarray(normals, dtype=np.float64)
    if p.ndim != 2 or n.ndim != 2:
        raise ValueError(f"points and normals must be (N, 3) arrays, got {p.shape} and {n.shape}")
    c = None if com is None else np.asarray(com, dtype=np.float64).reshape(-1).tolist()
    return _core.grasp_detect(p, n, c, **params)


def trial(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    **params: Any,
) -> TrialResult:
    """Tries ``grasp`` on the object (a YCB id or ``Mesh``) at ``object_pose`` in rapier.

    The object is a free dynamic body (convex decomposition, cached per mesh); the palm is fixed at
    the grasp pose; the fingers close under motor control for ``close_time`` (0.4 s) without gravity,
    then gravity acts for ``hold_time`` (1 s). ``success`` means the centre of mass moved at most
    ``max_displacement`` (0.02 m) under gravity and both fingers still touch the object.
    """
    return _core.grasp_trial(_mesh(object_id), _pose(object_pose), grasp, **params)


def collides(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    grasp: Grasp,
    **gripper: Any,
) -> bool:
    """Whether the open gripper of ``grasp`` intersects the object's true surface (convex parts)."""
    return _core.grasp_collides(_mesh(object_id), _pose(object_pose), grasp, **gripper)


def model_cloud(
    object_id: str | _objects.Mesh,
    object_pose: Sequence[float] | np.ndarray,
    n: int = 16384,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points and outward normals sampled uniformly by area on the object's surface, world."""
    return _core.grasp_model_cloud(_mesh(object_id), _pose(object_pose), int(n), int(seed))
