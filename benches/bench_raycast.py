"""The probe's ray and sphere casts against trimesh's ray casting, same mesh and rays, one run.

    python benches/bench_raycast.py
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import trimesh

import fistd  # noqa: F401
from fistd import objects


def timed(f, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    print(f"trimesh {trimesh.__version__}, ray backend: {trimesh.ray.ray_triangle.__name__ if not trimesh.ray.has_embree else 'embree'}")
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
        tm.ray.intersects_first(o[:10], d[:10])  # build trimesh's acceleration structure first
        t_ref, _ = timed(lambda: tm.ray.intersects_first(o, d), repeat=1)
        t_ray, _ = timed(lambda: env.cast_rays(o, d))
        t_sph, _ = timed(lambda: env.cast_spheres(o, d))
        print(
            f"{object_id:26s} {n} rays: trimesh {n / t_ref:9.0f}/s | fistd rays {n / t_ray:9.0f}/s "
            f"({t_ref / t_ray:5.1f}x) | fistd probe-sphere casts {n / t_sph:9.0f}/s ({t_ref / t_sph:5.1f}x)"
        )


if __name__ == "__main__":
    main()
