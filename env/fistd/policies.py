"""Scripted exploration policies: baselines for agents, and the touch patterns behind the demo.

Each policy maps an observation to an action of ``fistd/TactileExplore-v0`` and can be reset.
"""

from __future__ import annotations

import math

import numpy as np

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice), shape (n, 3)."""
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    az = (np.arange(n) * GOLDEN_ANGLE) % (2 * math.pi)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(az), r * np.sin(az), z], axis=1)


def poke_action(direction: np.ndarray, aim: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The poke action approaching from the side ``direction`` points to (towards the centre)."""
    x, y, z = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    az = math.atan2(y, x)
    el = math.asin(max(-1.0, min(1.0, z)))
    return np.array([az / math.pi, el / (math.pi / 2), aim[0], aim[1]], dtype=np.float32)


class SpreadPokes:
    """Pokes from ``n`` evenly spread sides, aimed at the workspace centre, in a seeded random order
    and a random global rotation, so that repeated episodes do not touch the same places."""

    def __init__(self, n: int = 32, seed: int | None = None) -> None:
        self.n = n
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        d = fibonacci_directions(self.n)
        q = self._rng.normal(size=4)
        q /= np.linalg.norm(q)
        self._dirs = d @ _quat_matrix(q).T
        self._rng.shuffle(self._dirs)
        self._i = 0

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        a = poke_action(self._dirs[self._i % self.n])
        self._i += 1
        return a


class RandomPokes:
    """Uniformly random poke actions (the agent-free baseline)."""

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        return self._rng.uniform(-1, 1, size=4).astype(np.float32)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
