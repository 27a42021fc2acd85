"""The model behind ``fistd explore``: mixed pokes and strokes in one episode, and what a session
records (test-set observations, Minari datasets, GLB/PLY exports)."""

import fistd
import gymnasium as gym
import numpy as np
import pytest
import trimesh
from fistd.export import Z_UP_TO_Y_UP, save_episode
from fistd.recognition import testset
from fistd.sampling import SamplingSession


@pytest.fixture(scope="module")
def session():
    s = SamplingSession("025_mug", seed=3)
    rng = np.random.default_rng(0)
    for _ in range(12):
        u = rng.normal(size=3)
        s.poke_towards_centre(u / np.linalg.norm(u) * s.radius)
    s.stroke_to(np.zeros(3))
    return s


def test_step_as_reads_the_action_in_the_mode_asked():
    a = np.array([0.3, 0.4, 0.1, -0.2], np.float32)
    env1 = gym.make("fistd/TactileExplore-v0", observe_variance=False).unwrapped
    env2 = gym.make("fistd/TactileExplore-v0", observe_variance=False).unwrapped
    env1.reset(seed=1)
    env2.reset(seed=1)
    o1, *_ = env1.step(a)
    o2, *_ = env2.step_as("poke", a)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    # A move in a poke env: the probe moves by max_step along the action (nothing in the way high
    # above the object), and the touch counts.
    start = o2["probe"] * env2.workspace_radius
    o3, *_, info = env2.step_as("move", np.array([1.0, 0.0, 0.0], np.float32))
    np.testing.assert_allclose(o3["probe"] * env2.workspace_radius - start, [0.01, 0, 0], atol=1e-6)
    assert info["touches"] == 2
    with pytest.raises(ValueError, match=r"a move action must have shape \(3,\)"):
        env2.step_as("move", a)
    with pytest.raises(ValueError, match="mode must be 'poke' or 'move'"):
        env2.step_as("stroke", a[:3])


def test_a_poke_travels_the_line_asked():
    """A poke through a point of the true surface, along the inward normal there, touches the
    object within a probe radius of that point (the probe's centre stops one radius out)."""
    s = SamplingSession("003_cracker_box", seed=0)
    pts, nrm = fistd.grasp.model_cloud(s.mesh, s.info["object_pose"], n=50, seed=2)
    hits = 0
    for p, n in zip(pts, nrm, strict=True):
        if np.linalg.norm(p - (p @ n) * n) > 0.8 * s.radius:
            continue
        before = s.info["n_contacts"]
        s.poke(p, -n)
        if s.info["n_contacts"] > before:
            hits += 1
            contact = s.cloud()["points"][-1]
            assert np.linalg.norm(contact - p) < 0.012
    assert hits >= 10


def test_strokes_slide_and_stay_in_the_workspace(session):
    c = session.cloud()
    assert len(c["points"]) > 50  # a stroke senses a contact per sub-step in contact
    assert np.linalg.norm(session.probe) <= session.radius + 1e-6
    assert {r["mode"] for r in session.record} == {"poke", "move"}
    assert session.top5()[0][0] == "025_mug"


def test_variance_cells_are_the_fields_cells(session):
    cells, var = session.variance_cells()
    assert cells.shape == (len(var), 3) and 0 <= var.min() and var.max() <= 1
    # Cells holding contacts are known: their variance is well below the untouched far corner's.
    pts = session.cloud()["points"]
    near = np.linalg.norm(cells[:, None] - pts[None], axis=2).min(1) < 0.003
    assert near.any() and var[near].mean() < 0.5 < var[np.argmax(np.linalg.norm(cells, axis=1))]


def test_a_session_saves_as_a_test_set_observation(session, tmp_path):
    path = tmp_path / "mine.npz"
    session.save_observation(path)
    session.save_observation(path)
    rows = testset.load(path)
    assert len(rows) == 2 and rows[0]["id"] == "025_mug" and rows[0]["pattern"] == "human"
    assert len(rows[0]["points"]) == min(512, len(session.cloud()["points"]))
    np.testing.assert_allclose(rows[0]["pose"], session.info["object_pose"])


def test_a_session_saves_as_a_minari_dataset(session, tmp_path, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    ds = session.save_minari("fistd/test-human-v0", author="pytest")
    again = minari.load_dataset("fistd/test-human-v0")
    ep = next(again.iterate_episodes())
    n = len(session.record)
    assert ds.total_steps == n and len(ep.actions["mode"]) == n
    assert ep.observations["points"].shape[0] == n + 1
    modes = [r["mode"] for r in session.record]
    np.testing.assert_array_equal(ep.actions["mode"], [0 if m == "poke" else 1 for m in modes])
    last = session.record[-1]
    np.testing.assert_array_equal(ep.observations["points"][-1], last["obs"]["points"])
    assert bool(ep.truncations[-1])


def test_episodes_export_to_glb_and_ply(session, tmp_path):
    glb = save_episode(tmp_path / "s.glb", session, surface=True)
    scene = trimesh.load(glb)
    assert {"object", "contacts", "normals", "free", "surface"} <= set(scene.geometry)
    # The contacts come back where they were, once glTF's +Y up is turned back to +Z.
    node = next(n for n in scene.graph.nodes_geometry if scene.graph[n][1] == "contacts")
    to_world = np.linalg.inv(Z_UP_TO_Y_UP) @ scene.graph[node][0]
    world = trimesh.transform_points(scene.geometry["contacts"].vertices, to_world)
    np.testing.assert_allclose(np.sort(world, axis=0), np.sort(session.cloud()["points"], axis=0), atol=1e-6)
    ply = trimesh.load(save_episode(tmp_path / "s.ply", session))
    c = session.cloud()
    assert len(ply.vertices) == len(c["points"]) + len(c["free"])
    np.testing.assert_allclose(ply.vertices[: len(c["points"])], c["points"])
    with pytest.raises(ValueError, match=r"valid: \.glb .*\.ply"):
        save_episode(tmp_path / "s.obj", session)
