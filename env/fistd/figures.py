"""Pictures for the docs, each from one command (matplotlib, in the ``train`` extra):

    fistd figures reconstruction --object 003_cracker_box --pokes 32 --out docs/img/reconstruction.png
    fistd figures grasp --object 006_mustard_bottle --out docs/img/grasp.png
    fistd figures policies --object 025_mug --out docs/img/policies.png

``reconstruction``: the true mesh, the tactile cloud of ``--pokes`` spread pokes (contacts and
normals), and the uGPIS and GPIS surfaces of that cloud side by side, each titled with its Chamfer
distance to the true surface (the measure of ``fistd reconstruction``). ``grasp``: the top-ranked
full-model grasp (Alg. 2) on the object, with its contacts, closing line and approach direction (red), and the
object where the rapier trial left it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from fistd.text import plain

GREY, RED, GREEN, BLUE, GOLD = "#b8b8c4", "#d62828", "#3cb46e", "#4a7fd6", "#e0b000"


def _axes3d(fig: Any, panels: int, position: int, title: str, lo: np.ndarray, hi: np.ndarray) -> Any:
    # Artists draw in the order added (contacts over the mesh), not by matplotlib's depth guess.
    ax = fig.add_subplot(1, panels, position, projection="3d", computed_zorder=False)
    ax.set_title(title, fontsize=9)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
    ax.view_init(elev=22, azim=-60)
    return ax


def _mesh(ax: Any, vertices: np.ndarray, faces: np.ndarray, color: str) -> None:
    ax.plot_trisurf(*vertices.T, triangles=faces, color=color, linewidth=0, antialiased=False, shade=True)


def _world_mesh(object_id: str, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from fistd import objects
    from fistd.export import _pose_matrix

    m = objects.load(object_id)
    t = _pose_matrix(pose)
    return m.vertices @ t[:3, :3].T + t[:3, 3], m.faces


def reconstruction(object_id: str, pokes: int, seed: int, out: Path) -> Path:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import SpreadPokes
    from fistd.reconstruction import GPIS_D_N, chamfer_mm, explore, true_surface_points
    from fistd.surface import GPIS, UGPIS

    env = gym.make("fistd/TactileExplore-v0", object_id=object_id, max_touches=pokes)
    cloud, info = explore(env, SpreadPokes(pokes, seed=seed), pokes, seed)
    env.close()
    pose = np.asarray(info["object_pose"])
    verts, faces = _world_mesh(object_id, pose)
    truth = true_surface_points(info, 16384, seed)
    lo, hi = verts.min(0), verts.max(0)
    fig = plt.figure(figsize=(14, 3.9), dpi=110)
    ax = _axes3d(fig, 4, 1, f"{object_id} (true mesh)", lo, hi)
    _mesh(ax, verts, faces, GREY)
    pts, nrm = cloud["points"], cloud["normals"]
    ax = _axes3d(fig, 4, 2, f"{pokes} spread pokes: {len(pts)} contacts", lo, hi)
    ax.scatter(*pts.T, s=8, c=RED, depthshade=False)
    ax.quiver(*pts.T, *(0.012 * nrm).T, color=GOLD, linewidth=0.8)
    for i, (name, model) in enumerate(
        [
            ("uGPIS", UGPIS(pts, cloud["free"]).fit()),
            ("GPIS", GPIS(pts, nrm, d_n=GPIS_D_N).fit()),
        ]
    ):
        s = model.surface()
        sampled, _ = model.sample_surface(16384)
        cd = chamfer_mm(sampled, truth) if len(sampled) else float("nan")
        ax = _axes3d(fig, 4, 3 + i, f"{name}: Chamfer {cd:.1f} mm", lo, hi)
        if len(s.faces):
            _mesh(ax, s.vertices, s.faces, GREEN if name == "uGPIS" else BLUE)
        ax.scatter(*pts.T, s=3, c=RED, depthshade=False)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def grasp(object_id: str, seed: int, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fistd import grasp as fg
    from fistd import objects
    from fistd.export import _pose_matrix

    mesh = objects.load(object_id)
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    pts, nrm = fg.model_cloud(mesh, pose, n=16384, seed=seed)
    found = fg.detect(pts, nrm, com=pose[:3])
    if not found:
        raise RuntimeError(f"no grasp found on {object_id}")
    g = found[0]
    trial = fg.trial(mesh, pose, g)
    lo, hi = mesh.vertices.min(0) - 0.02, mesh.vertices.max(0) + 0.02
    fig = plt.figure(figsize=(9, 4.4), dpi=110)
    ax = _axes3d(fig, 2, 1, f"{object_id}: top-ranked grasp of {len(found)} (score {g.score:.2f})", lo, hi)
    _mesh(ax, mesh.vertices, mesh.faces, GREY)
    c = np.asarray(g.contacts)
    ax.plot(*c.T, color=GOLD, linewidth=2.5)
    ax.scatter(*c.T, s=40, c=GOLD, depthshade=False)
    frame = _pose_matrix(np.asarray(g.pose))
    centre = frame[:3, 3]
    # The grasp frame's x points from the fingertips back to the palm; the gripper comes along -x.
    back = frame[:3, 0]
    ax.quiver(*(centre + 0.08 * back), *(-0.05 * back), color=RED, linewidth=2)
    fp = np.asarray(trial.final_pose)
    moved = _pose_matrix(fp)
    after = mesh.vertices @ moved[:3, :3].T + moved[:3, 3]
    verdict = "held" if trial.success else "dropped"
    ax = _axes3d(fig, 2, 2, f"after the trial: {verdict} (moved {1e3 * trial.displacement:.1f} mm)", lo, hi)
    _mesh(ax, after, mesh.faces, GREEN if trial.success else BLUE)
    ax.plot(*c.T, color=GOLD, linewidth=2.5)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


#: Height (px) of the title band above each tile.
TITLE_HEIGHT = 26

#: The scripted policies pictured, with their action mode and touches.
POLICIES = [
    ("SpreadPokes", "poke", 32),
    ("RandomPokes", "poke", 32),
    ("MaxVariance", "poke", 32),
    ("OneSide", "poke", 32),
    ("Clustered", "poke", 32),
    ("Strokes", "move", 192),
    ("Press", "mixed", 64),
]


def policies(object_id: str, seed: int, out: Path) -> Path:
    """One frame per scripted policy after its episode on ``object_id`` (the env's own
    rasteriser, no matplotlib), tiled four to a row, with the policy's name burnt in by the title
    row."""
    import gymnasium as gym

    import fistd  # noqa: F401  (registers the env)
    from fistd import policies as scripted
    from fistd.images import write_png

    tiles = []
    for name, mode, touches in POLICIES:
        env = gym.make(
            "fistd/TactileExplore-v0",
            object_id=object_id,
            action_mode="poke" if mode == "mixed" else mode,
            max_touches=touches,
            observe_variance=name == "MaxVariance",
            render_mode="rgb_array",
            render_options={"width": 360, "height": 270},
        )
        obs, _ = env.reset(seed=seed)
        cls = getattr(scripted, name)
        policy = cls(touches, seed=seed) if name in ("SpreadPokes", "Press") else cls(seed=seed)
        for _ in range(touches):
            obs, *_ = scripted.step_policy(env, policy, obs)
        frame = env.render()
        n = env.unwrapped.tactile_cloud()["points"].shape[0]
        env.close()
        tiles.append(_titled(frame, f"{name}: {touches} touches, {n} contacts"))
    cols = 4
    blank = np.empty_like(tiles[0])
    blank[:] = tiles[0][-1, -1]  # the frame's background ...
    blank[:TITLE_HEIGHT] = 255  # ... under an empty title band
    tiles += [blank] * (-len(tiles) % cols)  # blank tiles fill the last row
    rows = [np.concatenate(tiles[i : i + cols], axis=1) for i in range(0, len(tiles), cols)]
    write_png(out, np.concatenate(rows, axis=0))
    return out


def _titled(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with a white band above it carrying ``text`` (matplotlib's Agg text renderer)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = TITLE_HEIGHT, frame.shape[1]
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    fig.text(0.02, 0.3, text, fontsize=9)
    fig.canvas.draw()
    band = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
    plt.close(fig)
    return np.concatenate([band[:h, :w], frame], axis=0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fistd figures", description=plain(__doc__.split("\n\n")[0]))
    sub = ap.add_subparsers(dest="figure", required=True)
    r = sub.add_parser("reconstruction", help="true mesh, tactile cloud, uGPIS and GPIS side by side")
    r.add_argument("--object", default="003_cracker_box")
    r.add_argument("--pokes", type=int, default=32)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", type=Path, default=Path("reconstruction.png"))
    q = sub.add_parser("policies", help="what each scripted policy touches")
    q.add_argument("--object", default="025_mug")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--out", type=Path, default=Path("policies.png"))
    g = sub.add_parser("grasp", help="the top-ranked full-model grasp and its trial")
    g.add_argument("--object", default="006_mustard_bottle")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", type=Path, default=Path("grasp.png"))
    a = ap.parse_args(argv)
    if a.figure == "reconstruction":
        path = reconstruction(a.object, a.pokes, a.seed, a.out)
    elif a.figure == "policies":
        path = policies(a.object, a.seed, a.out)
    else:
        path = grasp(a.object, a.seed, a.out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
