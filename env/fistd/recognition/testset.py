"""The tactile test set (Section IV-B): every support-set object observed with the env's probe by
scripted, human-like sampling patterns, each observation downsampled to 512 points.

Patterns (one observation each, so at least three per object):

- ``spread``: discrete pokes from evenly spread sides (``fistd.policies.SpreadPokes``);
- ``random``: discrete pokes from random sides with random aim offsets (``RandomPokes``);
- ``strokes``: continuous strokes with the ``move`` primitive (``Strokes``): the probe is pushed
  towards the object while sliding sideways, changing its stroke direction every 12 steps, so it
  traces curves of contacts over the surface as a finger would.

Human-guided observations made in ``fistd explore`` (pattern ``"human"``) are written in the same
format (:func:`write`), so :func:`load` and ``fistd table1 --test-set`` read them alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fistd.recognition.dataset import downsample

PATTERNS = ("spread", "random", "strokes")
DEFAULT_PATH = Path(__file__).with_name("tactile_test_set.npz")


#: Actions per pattern: pokes sense one contact each (random pokes often miss), a stroke step many.
ACTIONS = {"spread": 320, "random": 640, "strokes": 384}


def observe(object_id: str, pattern: str, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One observation: ``(points, normals, object_pose)`` in the world frame (all contacts)."""
    cloud, pose = observe_cloud(object_id, pattern, seed)
    return cloud["points"], cloud["normals"], pose


def observe_cloud(object_id: str, pattern: str, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One observation with everything sensed: the env's ``tactile_cloud()`` (``points``,
    ``normals``, ``free``; world, float64) and the object pose."""
    import gymnasium as gym

    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import RandomPokes, SpreadPokes, Strokes

    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    mode = "move" if pattern == "strokes" else "poke"
    steps = ACTIONS[pattern]
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id=object_id,
        action_mode=mode,
        max_touches=ACTIONS[pattern],
        observe_variance=False,
    )
    obs, info = env.reset(seed=seed)
    policies = {
        "spread": lambda: SpreadPokes(steps, seed=seed),
        "random": lambda: RandomPokes(seed=seed),
        "strokes": lambda: Strokes(turn_every=12, push=0.6, seed=seed),
    }
    policy = policies[pattern]()
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            break
    cloud = {k: np.asarray(v, np.float64) for k, v in env.unwrapped.tactile_cloud().items()}
    pose = np.asarray(info["object_pose"], np.float64)
    env.close()
    return cloud, pose


def build(
    ids: Sequence[str], path: Path = DEFAULT_PATH, n_points: int = 512, seed: int = 0, progress: bool = True
) -> Path:
    """Makes the test set and writes it as ``.npz`` (ragged clouds concatenated with offsets)."""
    rows = []
    it = [(i, oid, pat) for i, oid in enumerate(ids) for pat in PATTERNS]
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="tactile test set", unit="obs")
    for i, oid, pat in it:
        s = seed * 100_000 + i * 10 + PATTERNS.index(pat)
        p, n, pose = observe(oid, pat, s)
        p, n = downsample(p, n, n_points, s)
        rows.append({"id": oid, "pattern": pat, "points": p, "normals": n, "pose": pose})
    return write(rows, path)


def write(rows: Sequence[dict], path: Path = DEFAULT_PATH) -> Path:
    """Writes observations (dicts as :func:`load` returns them: ``id``, ``pattern``, ``points``,
    ``normals``, ``pose``) as the test set's ``.npz``: ragged clouds concatenated with offsets."""
    if not rows:
        raise ValueError("a test set needs at least one observation")
    path = Path(path)
    offsets = np.cumsum([0] + [len(r["points"]) for r in rows])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        ids=np.array([r["id"] for r in rows]),
        patterns=np.array([r["pattern"] for r in rows]),
        points=np.concatenate([r["points"] for r in rows]).astype(np.float32),
        normals=np.concatenate([r["normals"] for r in rows]).astype(np.float32),
        poses=np.stack([np.asarray(r["pose"], np.float64) for r in rows]),
        offsets=offsets,
    )
    return path


def load(path: Path = DEFAULT_PATH) -> list[dict]:
    """The observations: dicts with ``id``, ``pattern``, ``points``, ``normals``, ``pose``."""
    z = np.load(path)
    o = z["offsets"]
    return [
        {
            "id": str(z["ids"][i]),
            "pattern": str(z["patterns"][i]),
            "points": z["points"][o[i] : o[i + 1]].astype(np.float64),
            "normals": z["normals"][o[i] : o[i + 1]].astype(np.float64),
            "pose": z["poses"][i],
        }
        for i in range(len(z["ids"]))
    ]
