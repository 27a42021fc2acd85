"""Meshes that arrive wrong: each case of the edges issue, checked against trimesh's numbers for
the mesh as it should be."""

import warnings

import fistd
import numpy as np
import pytest
import trimesh
from fistd.objects import MeshRepairWarning, from_arrays, load_file

EDGE = (0.06, 0.04, 0.03)


def reference_box() -> trimesh.Trimesh:
    return trimesh.creation.box(EDGE)


def assert_same_solid(mesh: fistd.objects.Mesh, ref: trimesh.Trimesh, mass: float, rel: float = 1e-9) -> None:
    assert mesh.volume == pytest.approx(ref.volume, rel=rel)
    assert mesh.area == pytest.approx(ref.area, rel=rel)
    expected = ref.moment_inertia * mass / ref.volume
    np.testing.assert_allclose(mesh.inertia, expected, rtol=100 * rel, atol=1e-15)


def windings(mesh: fistd.objects.Mesh) -> set[tuple[tuple[float, ...], ...]]:
    """Each face as its corners' coordinates from the smallest one on, in winding order (vertex
    numbering may differ): equal sets, equal faces with equal windings."""
    out = set()
    for f in mesh.faces:
        corners = [tuple(mesh.vertices[i]) for i in f]
        k = corners.index(min(corners))
        out.add(tuple(corners[k:] + corners[:k]))
    return out


def write_double_ply(path, mesh: trimesh.Trimesh) -> None:
    """An ASCII PLY whose coordinates are declared double (trimesh's exporter writes float32)."""
    header = (
        f"ply\nformat ascii 1.0\nelement vertex {len(mesh.vertices)}\n"
        "property double x\nproperty double y\nproperty double z\n"
        f"element face {len(mesh.faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rows = [" ".join(repr(float(c)) for c in v) for v in mesh.vertices]
    rows += ["3 " + " ".join(str(int(i)) for i in f) for f in mesh.faces]
    path.write_text(header + "\n".join(rows) + "\n")


def test_open_surfaces_are_closed_or_refused(tmp_path):
    ref = reference_box()
    top = ref.triangles_center[:, 2] > EDGE[2] / 2 - 1e-9
    lidless = trimesh.Trimesh(ref.vertices, ref.faces[~top], process=False)
    assert not lidless.is_watertight
    with pytest.warns(MeshRepairWarning, match="1 holes closed"):
        m = from_arrays(lidless.vertices, lidless.faces, 0.2)
    assert m.repairs["filled_holes"] == 1 and m.repairs["open_edges"] == 0
    assert_same_solid(m, ref, 0.2)
    assert trimesh.Trimesh(m.vertices, m.faces).is_watertight
    # A sheet encloses nothing whatever is closed: refused, naming why.
    sheet = trimesh.creation.box(EDGE)
    bottom = sheet.triangles_center[:, 2] < -EDGE[2] / 2 + 1e-9
    with pytest.raises(ValueError, match="encloses no volume"), warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        from_arrays(sheet.vertices, sheet.faces[bottom], 0.2)
    # Two fans meeting at one vertex: no simple loop closes the boundary.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float) * 0.05
    with pytest.raises(ValueError, match="not a closed surface after repair .*boundary edges left open"):
        from_arrays(v, [[0, 1, 2], [0, 3, 4]], 0.1)


def test_duplicated_faces_are_dropped(tmp_path):
    ref = reference_box()
    doubled = np.concatenate([ref.faces, ref.faces[:5]])
    path = tmp_path / "doubled.ply"
    trimesh.Trimesh(ref.vertices, doubled, process=False).export(path)
    with pytest.warns(MeshRepairWarning, match="5 duplicated faces dropped"):
        m = load_file(path, 0.3)
    assert_same_solid(m, ref, 0.3, rel=1e-6)  # trimesh's PLY stores float32


def test_inside_out_meshes_face_outward_and_grasps_are_found():
    ref = reference_box()
    good = from_arrays(ref.vertices, ref.faces, 0.3)
    with pytest.warns(MeshRepairWarning, match="12 faces turned to face outward"):
        flipped = from_arrays(ref.vertices, ref.faces[:, ::-1], 0.3)
    assert_same_solid(flipped, ref, 0.3)
    assert windings(flipped) == windings(good)
    pose = np.array([0, 0, 0.1, 0, 0, 0, 1.0])
    points, normals = fistd.grasp.model_cloud(flipped, pose, n=600, seed=0)
    outward = np.einsum("ij,ij->i", normals, points - pose[:3])
    assert (outward > 0).all()
    assert len(fistd.grasp.detect(points, normals)) > 0


def test_float32_files_far_from_the_origin(tmp_path):
    ref = reference_box()
    near = from_arrays(ref.vertices, ref.faces, 0.3)
    # 100 km away, an STL's float32 coordinates are 7.8 mm apart: the shape is gone. Refused.
    far = ref.copy()
    far.apply_translation([1e5, 0, 0])
    far.export(tmp_path / "far.stl")
    refused = r"float32 coordinates, rounded by up to 3\.906 mm.*save it near the origin"
    with pytest.raises(ValueError, match=refused):
        load_file(tmp_path / "far.stl", 0.3)
    # 10 km away they are 0.5 mm apart (0.6 % of the box): loaded with a warning.
    mid = ref.copy()
    mid.apply_translation([1e4, 0, 0])
    mid.export(tmp_path / "mid.stl")
    with pytest.warns(MeshRepairWarning, match="float32 coordinates are rounded by up to 0.488 mm"):
        load_file(tmp_path / "mid.stl", 0.3)
    # In double precision (PLY) or text (OBJ, read in f64) the far box is exact, and its volume
    # and inertia are those of the box at the origin (the mass properties fan from the bounds).
    write_double_ply(tmp_path / "far.ply", far)
    far.export(tmp_path / "far.obj", digits=12)
    for path in (tmp_path / "far.ply", tmp_path / "far.obj"):
        with warnings.catch_warnings():
            warnings.simplefilter("error", MeshRepairWarning)
            m = load_file(path, 0.3)
        assert m.repairs["storage_rounding"] == 0.0
        assert m.volume == pytest.approx(near.volume, rel=1e-9)
        np.testing.assert_allclose(m.inertia, near.inertia, rtol=1e-6, atol=1e-15)
        np.testing.assert_allclose(m.original_origin, [-1e5, 0, 0], atol=1e-6)


def test_ycb_meshes_lose_only_their_zero_thickness_fins():
    """The YCB scans are closed and outward; a few carry pairs of opposite slivers (≈1e-10 m²),
    which repair drops without changing the volume."""
    for oid in ["025_mug", "011_banana", "035_power_drill"]:
        m = fistd.objects.load(oid)
        r = m.repairs
        assert r["open_edges"] == r["nonmanifold_edges"] == r["flipped_faces"] == r["filled_holes"] == 0
        raw = trimesh.load(fistd.objects.ycb_dir() / f"{oid}.stl")
        assert m.volume == pytest.approx(raw.volume, rel=1e-6)
        assert m.area == pytest.approx(raw.area, rel=1e-6)
