"""Training data for the classifiers, made by the Rust core (Alg. 1 and the descriptors)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fistd import _core
from fistd import objects as library


def make_samples(
    ids: Sequence[str],
    per_class: int,
    seed: int,
    partial: bool = True,
    n_points: int = 512,
    progress: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``per_class`` samples of every object: ``(points (N, P, 3), normals (N, P, 3), labels (N,))``
    float32/int64, object frame then a uniform SO(3) rotation; Alg. 1 when ``partial`` (else the
    full model, the paper's "w/o aug")."""
    pts, nrm, lab = [], [], []
    it = list(enumerate(ids))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="samples", unit="object")
    for k, oid in it:
        p, n = _core.augment_samples(
            library.load(oid), per_class, seed * 1000 + k, partial=partial, rotate=True, n_points=n_points
        )
        pts.append(p)
        nrm.append(n)
        lab.append(np.full(per_class, k, dtype=np.int64))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(lab)


def descriptors(
    points: np.ndarray, normals: np.ndarray, triplets_per_point: int, scale_invariant: bool, seed: int
) -> np.ndarray:
    """Triangle-Net descriptors of a batch, ``(B, P·triplets_per_point, 24)`` float32."""
    return _core.batch_descriptors(
        np.ascontiguousarray(points, dtype=np.float32),
        np.ascontiguousarray(normals, dtype=np.float32),
        triplets_per_point,
        scale_invariant,
        seed,
    )


def downsample(points: np.ndarray, normals: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``n`` points, chosen uniformly without replacement (Section IV-B: 512)."""
    if len(points) <= n:
        return points, normals
    idx = np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))
    return points[idx], normals[idx]
