"""fistd.grasp: detection on a sampled box, bad input, trials on a box mesh file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fistd import grasp as fg
from fistd import objects


def box_cloud(half=(0.03, 0.02, 0.015), n=3000, seed=0):
    """Area-uniform points with outward normals on an axis-aligned box."""
    rng = np.random.default_rng(seed)
    h = np.asarray(half)
    areas = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]]).repeat(2)
    face = rng.choice(6, size=n, p=areas / areas.sum())
    pts = rng.uniform(-h, h, size=(n, 3))
    normals = np.zeros((n, 3))
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    pts[np.arange(n), axis] = sign * h[axis]
    normals[np.arange(n), axis] = sign
    return pts, normals


@pytest.fixture(scope="module")
def box_mesh(tmp_path_factory):
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path_factory.mktemp("grasp") / "box.stl"
    trimesh.creation.box(extents=(0.06, 0.04, 0.03)).export(path)
    return objects.load_file(path, 0.2)


def test_detect_on_a_box_returns_antipodal_grasps_best_first():
    p, n = box_cloud()
    grasps = fg.detect(p, n)
    assert len(grasps) > 20
    scores = [g.score for g in grasps]
    assert scores == sorted(scores, reverse=True) and scores[0] > 0.97
    g = grasps[0]
    assert len(g.pose) == 7 and abs(np.linalg.norm(g.pose[3:]) - 1) < 1e-9
    assert g.contacts.shape == (2, 3) and g.contact_normals.shape == (2, 3)
    assert g.opening in (pytest.approx(math.pi / 6), pytest.approx(math.pi / 3))
    assert g.depth in (0.02, 0.04)
    # the contacts sit on opposite faces
    assert np.dot(g.contact_normals[0], g.contact_normals[1]) < -0.9
    # with the centre of mass given, no more grasps survive than without
    assert len(fg.detect(p, n, com=[0, 0, 0])) <= len(grasps)


def test_bad_input_raises_value_error():
    p, n = box_cloud(n=100)
    with pytest.raises(ValueError, match="same length"):
        fg.detect(p, n[:50])
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fg.detect(bad, n)
    with pytest.raises(ValueError, match="at least"):
        fg.detect(p[:4], n[:4])
    with pytest.raises(ValueError, match="normal"):
        fg.detect(p, np.zeros_like(n))
    with pytest.raises(ValueError, match="unknown parameter"):
        fg.detect(p, n, n_interrest=3)
    with pytest.raises(ValueError, match="depths"):
        fg.detect(p, n, depths=[1.0])


def test_trial_holds_a_centred_grasp_and_drops_one_off_the_end(box_mesh):
    # grasp frame: x = world +z (approach from the top), closing along world y
    rot = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=float)  # columns x, y, z = x × y
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rot).as_quat()
    pose = [0, 0, 0, 0, 0, 0, 1]
    held = fg.trial(box_mesh, pose, fg.Grasp([0, 0, -0.005, *q], math.pi / 6))
    assert held.success and held.displacement < 0.005
    assert all(c is not None for c in held.contacts)
    dropped = fg.trial(box_mesh, pose, fg.Grasp([0.045, 0, -0.005, *q], math.pi / 6))
    assert not dropped.success and dropped.displacement > 0.1
    assert not fg.collides(box_mesh, pose, fg.Grasp([0, 0, -0.005, *q], math.pi / 6))
    assert fg.collides(box_mesh, pose, fg.Grasp([0, 0, -0.07, *q], math.pi / 6))


def test_detected_full_model_grasp_holds_the_mug():
    mesh = objects.load("025_mug")
    pose = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    p, n = fg.model_cloud(mesh, pose, 8192, 1)
    grasps = fg.detect(p, n, com=pose[:3])
    assert grasps
    results = [fg.trial(mesh, pose, g) for g in grasps[:3]]
    assert sum(r.success for r in results) >= 2, results


def test_grasp_refine_centres_the_fingers_on_the_contacts():
    from scipy.spatial.transform import Rotation

    p, n = box_cloud(n=4000, seed=1)
    grasps = fg.detect(p, n)
    moved = [g for g in grasps if g.offset != 0.0]
    assert len(moved) > len(grasps) // 4, "most placements on a 6 cm box start off-centre"
    for g in moved:
        local = Rotation.from_quat(g.pose[3:]).inv().apply(g.contacts.mean(axis=0) - np.asarray(g.pose[:3]))
        assert abs(local[1]) < 1e-3, f"contacts' midpoint {local[1]} m off the approach axis"
    # centring off: every grasp has its centre on the interest point's normal line
    assert all(g.offset == 0.0 for g in fg.detect(p, n, centring_tolerance=math.inf))


@pytest.mark.parametrize("object_id", ["024_bowl", "065-a_cups"])
def test_thin_walled_objects_get_grasps(object_id):
    # the far side of a wall thinner than the 3 mm contact patch faces away from the finger and is
    # left out of the patch; mixing both sides' normals made every such patch look like an edge
    mesh = objects.load(object_id)
    p, n = fg.model_cloud(mesh, [0, 0, 0, 0, 0, 0, 1.0], 16384, 0)
    grasps = fg.detect(p, n, com=[0, 0, 0])
    assert len(grasps) > 100 and grasps[0].score > 0.7
