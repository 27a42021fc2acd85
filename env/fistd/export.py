"""Episodes out to files that MeshLab and Blender open: the tactile cloud as PLY (points with their
normals and a colour per kind), and the whole scene — object, contacts, normals, free space, uGPIS
surface, grasp — as GLB (binary glTF 2.0, +Y up as glTF wants: fistd's +Z becomes +Y), in world metres.

    from fistd.export import save_episode
    save_episode("mug.glb", env.unwrapped, surface=True)   # or a fistd.sampling.SamplingSession
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

CONTACT = (220, 40, 40, 255)
FREE = (90, 160, 230, 255)
NORMAL = (250, 160, 40, 255)
OBJECT = (190, 190, 200, 255)
SURFACE = (60, 190, 110, 255)
GRASP = (255, 230, 0, 255)
#: fistd's world is +Z up, glTF's +Y: (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def write_cloud_ply(
    path: str | Path, points: np.ndarray, normals: np.ndarray | None = None, colors=None
) -> Path:
    """A binary little-endian PLY of ``(N, 3)`` points (float64 x, y, z), with ``nx, ny, nz`` when
    ``normals`` are given and ``red, green, blue`` (one RGB for all, or ``(N, 3)``)."""
    p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rows = np.zeros(len(p), dtype=fields)
    rows["x"], rows["y"], rows["z"] = p.T
    if normals is not None:
        n = np.asarray(normals, np.float32).reshape(-1, 3)
        rows["nx"], rows["ny"], rows["nz"] = n.T
    if colors is not None:
        c = np.broadcast_to(np.asarray(colors, np.uint8)[..., :3], (len(p), 3))
        rows["red"], rows["green"], rows["blue"] = c.T
    names = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment written by fistd",
        f"element vertex {len(p)}",
    ]
    header += [f"property {names[t]} {k}" for k, t in fields]
    header.append("end_header")
    path = Path(path)
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(rows.tobytes())
    return path


def _episode_parts(source: Any) -> tuple[dict[str, np.ndarray], Any, np.ndarray]:
    """``(cloud, true mesh, object pose)`` of an env (``TactileExploreEnv``, unwrapped or not), a
    ``SamplingSession`` or the explore app."""
    source = getattr(source, "session", source)  # the explore app: its session
    if hasattr(source, "mesh") and hasattr(source, "cloud"):  # a SamplingSession
        return source.cloud(), source.mesh, np.asarray(source.info["object_pose"])
    env = getattr(source, "unwrapped", source)
    return env.tactile_cloud(), env.current_mesh(), np.asarray(env._core.info()[1])


def _pose_matrix(pose: np.ndarray) -> np.ndarray:
    """The 4 × 4 transform of a pose (x, y, z, qx, qy, qz, qw)."""
    from fistd.reconstruction import _quat_matrix

    m = np.eye(4)
    m[:3, :3] = _quat_matrix(pose[3:])
    m[:3, 3] = pose[:3]
    return m


def episode_scene(
    source: Any,
    show_object: bool = True,
    surface: Any = None,
    grasp: Any = None,
    normal_length: float = 0.01,
):
    """A ``trimesh.Scene`` of the episode: ``object`` (unless concealed), ``contacts`` (points),
    ``normals`` (line segments), ``free`` (points), ``surface`` (a ``SurfaceMesh``, or ``True``
    to fit uGPIS on the cloud now), ``grasp`` (a ``fistd.grasp.Grasp``: its contacts and closing
    line)."""
    import trimesh

    cloud, mesh, pose = _episode_parts(source)
    scene = trimesh.Scene()
    if show_object:
        obj = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        obj.apply_transform(_pose_matrix(pose))
        obj.visual.face_colors = OBJECT
        scene.add_geometry(obj, geom_name="object")
    pts, nrm = cloud["points"], cloud["normals"]
    if len(pts):
        scene.add_geometry(
            trimesh.PointCloud(pts, colors=np.tile(CONTACT, (len(pts), 1))), geom_name="contacts"
        )
        segs = np.stack([pts, pts + normal_length * nrm], 1)
        lines = trimesh.load_path(segs)
        lines.colors = np.tile(NORMAL, (len(lines.entities), 1))
        scene.add_geometry(lines, geom_name="normals")
    if len(cloud["free"]):
        free = cloud["free"]
        scene.add_geometry(trimesh.PointCloud(free, colors=np.tile(FREE, (len(free), 1))), geom_name="free")
    if surface is True:
        from fistd.surface import UGPIS

        surface = UGPIS(pts, cloud["free"]).fit().surface() if len(pts) >= 4 else None
    if surface is not None and surface is not False:
        s = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
        s.visual.face_colors = SURFACE
        scene.add_geometry(s, geom_name="surface")
    if grasp is not None:
        c = np.asarray(grasp.contacts)
        for i, p in enumerate(c):
            ball = trimesh.creation.icosphere(2, 0.003)
            ball.apply_translation(p)
            ball.visual.face_colors = GRASP
            scene.add_geometry(ball, geom_name=f"grasp_contact_{i}")
        closing = trimesh.load_path(c[None])
        closing.colors = np.tile(GRASP, (len(closing.entities), 1))
        scene.add_geometry(closing, geom_name="grasp_closing")
    return scene


def save_episode(path: str | Path, source: Any, **scene_options: Any) -> Path:
    """Writes an episode: ``.glb`` the whole scene (:func:`episode_scene` options), ``.ply`` the
    contacts with their normals (red) followed by the free space (blue, zero normals)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".ply":
        cloud, _, _ = _episode_parts(source)
        pts = np.concatenate([cloud["points"], cloud["free"]])
        nrm = np.concatenate([cloud["normals"], np.zeros_like(cloud["free"])])
        col = np.concatenate(
            [np.tile(CONTACT[:3], (len(cloud["points"]), 1)), np.tile(FREE[:3], (len(cloud["free"]), 1))]
        ).astype(np.uint8)
        return write_cloud_ply(path, pts, nrm, col)
    if ext == ".glb":
        scene = episode_scene(source, **scene_options)
        scene.apply_transform(Z_UP_TO_Y_UP)  # glTF is +Y up; Blender turns it back to +Z
        path.write_bytes(scene.export(file_type="glb"))
        return path
    raise ValueError(f"unknown export format {path.suffix!r}; valid: .glb (the scene), .ply (the cloud)")
