"""The object library: ids, recentring, mass properties and file formats, checked against trimesh."""

import numpy as np
import pytest
import trimesh
from fistd import objects


def test_all_78_ycb_objects_are_available_and_load():
    ids = objects.available()
    assert len(ids) == 78
    assert "025_mug" in ids and "049_small_clamp" not in ids
    masses = {i: m for i, m, _ in objects.catalog()}
    assert masses["025_mug"] == pytest.approx(0.118)
    assert all(m > 0 for m in masses.values())


@pytest.mark.parametrize("object_id", ["025_mug", "011_banana", "037_scissors"])
def test_mesh_matches_trimesh_and_is_recentred(object_id):
    m = objects.load(object_id)
    assert m.vertices.dtype == np.float64 and m.vertices.shape[1] == 3
    assert m.faces.dtype == np.int64 and m.faces.shape[1] == 3
    assert m.name == object_id
    ref = trimesh.load_mesh(objects.ycb_dir() / f"{object_id}.stl")
    ref.merge_vertices()
    # Same surface, shifted so that the volume centroid is the origin.
    assert m.area == pytest.approx(ref.area, rel=1e-6)
    assert m.volume == pytest.approx(abs(ref.volume), rel=1e-5)
    shift = np.asarray(m.original_origin)
    np.testing.assert_allclose(-shift, ref.center_mass, atol=1e-6)
    # The same vertices, shifted, except the tips of the zero-thickness fins repair drops (one per
    # dropped pair, at most).
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(ref.vertices + shift).query(m.vertices)
    assert dist.max() < 1e-6
    assert 0 <= len(ref.vertices) - len(m.vertices) <= m.repairs["cancelling_faces"] // 2
    # Inertia of the solid at the YCB mass, against trimesh's (unit density, about the centroid).
    expect = ref.moment_inertia * (m.mass / abs(ref.volume))
    np.testing.assert_allclose(m.inertia, expect, rtol=1e-4, atol=1e-12)


def test_unknown_id_names_closest_valid_ids():
    with pytest.raises(KeyError, match="025_mug"):
        objects.load("025_mugg")
    with pytest.raises(KeyError, match="050_medium_clamp"):
        objects.load("049_small_clamp")


def test_file_formats_round_trip(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.04, 0.02))
    for ext in ("stl", "obj", "ply"):
        path = tmp_path / f"box.{ext}"
        box.export(path)
        m = objects.load_file(path, mass=0.5)
        assert m.volume == pytest.approx(0.1 * 0.04 * 0.02, rel=1e-5)
        assert len(m.vertices) == 8 and len(m.faces) == 12
        np.testing.assert_allclose(
            np.diag(m.inertia),
            0.5 / 12 * np.array([0.04**2 + 0.02**2, 0.1**2 + 0.02**2, 0.1**2 + 0.04**2]),
            rtol=1e-5,
        )
        out = tmp_path / f"out.{ext}"
        m.save(out)
        back = trimesh.load_mesh(out)
        assert back.volume == pytest.approx(m.volume, rel=1e-5)
    ascii_stl = tmp_path / "ascii.stl"
    ascii_stl.write_text(trimesh.exchange.stl.export_stl_ascii(box))
    assert objects.load_file(ascii_stl, mass=1.0).volume == pytest.approx(8e-5, rel=1e-5)


def test_bad_meshes_raise_value_error(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="empty"):
        objects.load_file(empty, mass=1.0)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError):
        objects.load_file(nan, mass=1.0)
    line = tmp_path / "line.obj"
    line.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="zero area"):
        objects.load_file(line, mass=1.0)
    box = tmp_path / "box.stl"
    trimesh.creation.box().export(box)
    with pytest.raises(ValueError, match="mass"):
        objects.load_file(box, mass=-1.0)
    with pytest.raises(OSError, match="does not exist"):
        objects.load_file(tmp_path / "missing.stl", mass=1.0)
    with pytest.raises(ValueError, match=".stl, .obj, .ply"):
        objects.load_file(tmp_path / "x.xyz", mass=1.0)
