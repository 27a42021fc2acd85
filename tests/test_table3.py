"""Table III's framework runner: the model placement it derives from registration, and one small
end-to-end run whose counts must add up."""

import numpy as np
import pytest
from fistd import grasp as fg
from fistd import objects, table3
from scipy.spatial.transform import Rotation


def test_model_in_world_inverts_the_registration_similarity():
    mesh = objects.load("025_mug")
    rot = Rotation.from_euler("xyz", [0.4, -1.1, 2.0])
    s, t = 1.13, np.array([0.02, -0.05, 0.11])
    m = np.eye(4)
    m[:3, :3] = s * rot.as_matrix()
    m[:3, 3] = t
    world, normals, com = table3.model_in_world(mesh, m, s, 2000, seed=4)
    obj_pts, obj_nrm = fg.model_cloud(mesh, [0, 0, 0, 0, 0, 0, 1], 2000, 4)
    # the registration maps the world (tactile) points back onto the model: y = s R x + t
    np.testing.assert_allclose(world @ m[:3, :3].T + t, obj_pts, atol=1e-12)
    np.testing.assert_allclose(normals @ rot.as_matrix().T, obj_nrm, atol=1e-12)
    np.testing.assert_allclose(s * rot.apply(com) + t, 0.0, atol=1e-12)


def test_novel_objects_lie_outside_the_support_set():
    from fistd.recognition import SUPPORT_SET

    novel = table3.novel_objects(10)
    assert len(novel) == len(set(novel)) == 10
    assert not set(novel) & set(SUPPORT_SET)


def test_one_object_per_scenario_end_to_end():
    res = table3.run(["037_scissors"], [table3.novel_objects(1)[0]], grasps=2, progress=False)
    for key in ("support", "novel"):
        rows = res[key]
        assert len(rows) == 3  # one observation per pattern
        assert all(r.path in ("model", "free") and 0 <= r.successes <= r.grasps == 2 for r in rows)
        s = table3.summarize(rows)
        assert s["total"] == 6 and s["model"][1] + s["free"][1] == 6
        assert s["rate"] == pytest.approx(100 * (s["model"][0] + s["free"][0]) / 6)
    text = table3.format_table(res)
    assert "Support set objects" in text and "Novel objects" in text and "(63.5 %)" in text


def test_cli_rejects_novel_objects_from_the_support_set():
    with pytest.raises(SystemExit):
        table3.main(["--support", "025_mug", "--novel", "025_mug", "--no-progress"])


@pytest.mark.parametrize("sheet", ["both", "void"])
def test_the_model_free_path_plans_on_the_chosen_ugpis_sheet(sheet):
    from types import SimpleNamespace

    import fistd
    from fistd.recognition.testset import observe_cloud

    class Unrecognised:  # sends every cloud down the model-free path
        def recognize(self, points, normals):
            return SimpleNamespace(success=False)

    cloud, _ = observe_cloud("055_baseball", "spread", 0)
    path, recognised, found = table3.framework_grasps(Unrecognised(), cloud, 0, ugpis_sheet=sheet)
    up, un = fistd.UGPIS(cloud["points"], cloud["free"]).fit().sample_surface(table3.N_POINTS, sheet=sheet)
    expected = fg.detect(up, un)
    assert (path, recognised) == ("free", "") and len(found) == len(expected)
    for g, e in zip(found[:5], expected[:5], strict=False):
        np.testing.assert_allclose(g.pose, e.pose, atol=1e-12)
