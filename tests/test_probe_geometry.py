"""The probe senses the true geometry: contacts and normals against trimesh's closest points, and
ray casts against trimesh's ray caster, on real YCB meshes.

The true normal at a point of a triangulated scan is its smooth (Phong) normal: trimesh's vertex
normals blended by the barycentric coordinates of the closest point. On the scan's edges and
vertices, where a face normal is undefined, it is the normal of the surface the mesh approximates.
"""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
import trimesh
from fistd import objects


def world_mesh(object_id, pose):
    m = objects.load(object_id)
    T = trimesh.transformations.quaternion_matrix(np.roll(pose[3:], 1))
    T[:3, 3] = pose[:3]
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    tm.apply_transform(T)
    return tm


@pytest.mark.parametrize("object_id", ["025_mug", "037_scissors", "043_phillips_screwdriver", "024_bowl"])
def test_poke_contacts_are_on_the_surface_with_true_normals(object_id):
    env = gym.make("fistd/TactileExplore-v0", object_id=object_id, max_touches=64).unwrapped
    rng = np.random.default_rng(1)
    pts, nrm, face_n = [], [], []
    for ep in range(4):
        _, info = env.reset(seed=ep)
        for _ in range(64):
            a = rng.uniform(-1, 1, 4)
            a[2:] *= 0.3
            *_, info = env.step(a.astype(np.float32))
        cloud = env.tactile_cloud()
        tm = world_mesh(object_id, info["object_pose"])
        closest, dist, tri = trimesh.proximity.closest_point(tm, cloud["points"])
        pts.append(dist)
        nrm.append(cloud["normals"])
        bary = trimesh.triangles.points_to_barycentric(tm.triangles[tri], closest)
        smooth = np.einsum("ij,ijk->ik", bary, tm.vertex_normals[tm.faces[tri]])
        face_n.append(smooth / np.linalg.norm(smooth, axis=1, keepdims=True))
        # Free-space points are probe centres: never closer to the object than the probe radius.
        free = cloud["free"][rng.choice(len(cloud["free"]), 100, replace=False)]
        _, dfree, _ = trimesh.proximity.closest_point(tm, free)
        assert dfree.min() >= 0.005 - 1e-4
        steps = np.linalg.norm(np.diff(cloud["free"], axis=0), axis=1)
        assert np.median(steps) <= 0.010 + 1e-9
    dist = np.concatenate(pts)
    cosang = np.einsum("ij,ij->i", np.concatenate(nrm), np.concatenate(face_n))
    assert len(dist) >= 60
    assert np.mean(dist < 5e-4) >= 0.99
    assert np.mean(cosang > np.cos(np.radians(18))) >= 0.99


def test_ray_casts_agree_with_trimesh():
    env = gym.make("fistd/TactileExplore-v0", object_id="025_mug").unwrapped
    _, info = env.reset(seed=4)
    tm = world_mesh("025_mug", info["object_pose"])
    rng = np.random.default_rng(0)
    n = 2000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origins = -0.3 * d + rng.uniform(-0.05, 0.05, (n, 3))
    dist, normals = env.cast_rays(origins, d)
    locs, idx_ray, idx_tri = tm.ray.intersects_location(origins, d, multiple_hits=False)
    ref = np.full(n, np.inf)
    ref[idx_ray] = np.linalg.norm(locs - origins[idx_ray], axis=1)
    hit = np.isfinite(ref)
    assert hit.sum() > 500
    agree = np.isfinite(dist) == hit
    assert agree.mean() > 0.995  # grazing rays may differ at float precision
    both = hit & np.isfinite(dist)
    np.testing.assert_allclose(dist[both], ref[both], atol=1e-5)
    # Sphere casts stop earlier than rays by at least nothing and at most the probe radius
    # for head-on hits.
    s = env.cast_spheres(origins, d)
    ok = both & np.isfinite(s)
    assert np.all(s[ok] <= dist[ok] + 1e-6)
