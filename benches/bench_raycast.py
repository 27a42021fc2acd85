"""The probe's ray and sphere casts against trimesh's ray casting, same mesh and rays, one run.

Peers: trimesh with Embree (``embreex``, trimesh's fast backend) and trimesh's pure-numpy
``ray_triangle`` backend (on fewer rays: it is slow). fistd runs on one thread, except
``ProbePredictor`` (the same probe casts against a posed support-set model, what the
``disambiguate`` policy predicts with), which spreads its casts over the process's thread pool.

    python benches/bench_raycast.py
"""

from __future__ import annotations

import time

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import trimesh
from fistd import objects


def best_of(f, *args, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f(*args)
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    print(f"trimesh {trimesh.__version__}, embree available: {trimesh.ray.has_embree}")
    for object_id in ["025_mug", "037_scissors", "035_power_drill"]:
        env = gym.make("fistd/TactileExplore-v0", object_id=object_id).unwrapped
        _, info = env.reset(seed=0)
        pose = info["object_pose"]
        m = objects.load(object_id)
        T = trimesh.transformations.quaternion_matrix(np.roll(pose[3:], 1))
        T[:3, 3] = pose[:3]
        tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
        tm.apply_transform(T)
        rng = np.random.default_rng(0)
        n = 20_000
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = -0.3 * d + rng.uniform(-0.05, 0.05, (n, 3))
        rows = []
        if trimesh.ray.has_embree:
            emb = trimesh.ray.ray_pyembree.RayMeshIntersector(tm)
            emb.intersects_first(o[:10], d[:10])  # build the BVH outside the timing
            rows.append(("trimesh+embree", n, best_of(emb.intersects_first, o, d)))
        pure = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
        k = 500
        pure.intersects_first(o[:10], d[:10])
        rows.append(("trimesh ray_triangle", k, best_of(pure.intersects_first, o[:k], d[:k], repeat=1)))
        t_ray = best_of(env.cast_rays, o, d)
        t_sph = best_of(env.cast_spheres, o, d)
        world_to_model = np.linalg.inv(T)
        pred = fistd._core.ProbePredictor([m], env.probe_radius)
        lengths = np.full(n, 0.6)
        got = pred.travel([0], world_to_model[None], o, d, lengths)[0]
        want = env.cast_spheres(o, d, 0.6)
        assert np.allclose(got[np.isfinite(want)], want[np.isfinite(want)], atol=1e-6)  # same casts
        t_pred = best_of(pred.travel, [0], world_to_model[None], o, d, lengths)
        line = (
            f"{object_id:24s} fistd rays {n / t_ray:10.0f}/s, probe-sphere casts {n / t_sph:9.0f}/s, "
            f"ProbePredictor {n / t_pred:9.0f}/s (all threads)"
        )
        for name, count, t in rows:
            rate = count / t
            ratios = f"fistd rays {n / t_ray / rate:6.1f}x, spheres {n / t_sph / rate:6.1f}x"
            line += f" | {name} {rate:9.0f}/s ({ratios})"
        print(line)


if __name__ == "__main__":
    main()
