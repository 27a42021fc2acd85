"""``fistd explore``: the interactive tactile sampling environment (Section IV-A, Fig. 5a) in the
browser, drawn with viser (three.js in the page, a Python server on 127.0.0.1).

A person moves the probe's handle (drag its arrows and rings, or type a position), pokes along
the handle's line or towards the centre, strokes (the probe follows the handle with
move-and-slide when the handle is released in stroke mode), and watches the contacts, their
normals, the free space, the variance field and the uGPIS surface form, with the classifier's
top 5 after every touch. Buttons ask the recogniser for its decision, plan the FIST-D grasp and
replay its trial, and save the session as a tactile test-set observation and as a Minari
dataset. The model behind it is :class:`fistd.sampling.SamplingSession`.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from fistd.sampling import SamplingSession

CONTACT = (220, 40, 40)
NORMAL = (250, 160, 40)
FREE = (90, 160, 230)
PROBE = (255, 140, 0)
OBJECT = (190, 190, 200)
SURFACE = (60, 190, 110)


def _wxyz(xyzw) -> tuple[float, float, float, float]:
    x, y, z, w = (float(v) for v in xyzw)
    return (w, x, y, z)


def _rotate(wxyz, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``wxyz``."""
    w, x, y, z = wxyz
    q = np.array([x, y, z])
    return v + 2.0 * np.cross(q, np.cross(q, v) + w * v)


def _look_at_centre(position: np.ndarray) -> tuple[float, float, float, float]:
    """The rotation whose −z axis points from ``position`` to the origin (the poke direction)."""
    d = -np.asarray(position, np.float64)
    n = np.linalg.norm(d)
    if n < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    d /= n
    z = -d  # the frame's +z points away from the centre
    a = np.cross([0.0, 0.0, 1.0], z)
    s, c = np.linalg.norm(a), float(z[2])
    if s < 1e-9:
        return (1.0, 0.0, 0.0, 0.0) if c > 0 else (0.0, 1.0, 0.0, 0.0)
    half = np.arctan2(s, c) / 2.0
    axis = a / s
    return (float(np.cos(half)), *(float(v) for v in np.sin(half) * axis))


def draw_object(scene: Any, mesh: Any, pose, visible: bool = True) -> Any:
    """The object's mesh at ``pose`` (x, y, z, qx, qy, qz, qw)."""
    return scene.add_mesh_simple(
        "/object",
        mesh.vertices,
        mesh.faces,
        color=OBJECT,
        position=tuple(pose[:3]),
        wxyz=_wxyz(pose[3:]),
        visible=visible,
    )


def draw_touches(scene: Any, cloud: dict[str, np.ndarray], probe: np.ndarray, probe_radius: float) -> None:
    """The probe, the contacts and their normals (1 cm)."""
    pts, nrm = cloud["points"], cloud["normals"]
    scene.add_icosphere("/probe", radius=probe_radius, color=PROBE, position=tuple(probe))
    scene.add_point_cloud("/contacts", pts, CONTACT, point_size=0.003, point_shape="circle")
    scene.add_line_segments("/normals", np.stack([pts, pts + 0.01 * nrm], 1), NORMAL, thickness=0.0006)


def top5_table(top5) -> str:
    """The classifier's top 5 as a markdown table ("" without a classifier)."""
    rows = "".join(f"| {oid} | {p:.3f} |\n" for oid, p in top5)
    return f"| classifier top 5 | p |\n|---|---|\n{rows}" if rows else ""


class ExploreApp:
    """The page: a viser server showing and driving one :class:`SamplingSession`.

    Args:
        session: what is sampled.
        host, port: where to serve (127.0.0.1; port 0 picks a free one).
        out_dir: where "save" writes (``fistd-sessions/`` in the working folder).
    """

    def __init__(
        self, session: SamplingSession, host: str = "127.0.0.1", port: int = 8080, out_dir: Path | None = None
    ):
        import viser

        self.session = session
        self.out_dir = Path(out_dir or "fistd-sessions")
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        r = session.radius
        cam = self.server.initial_camera
        cam.up, cam.look_at, cam.near = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.001
        cam.position = (1.7 * r, -1.7 * r, 1.2 * r)
        self.lock = threading.Lock()
        self.status = "ready"
        self._extra: dict[str, Any] = {}  # surface and grasp nodes, cleared with the episode
        self._build_gui()
        self._draw_object()
        self.redraw()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    # -- layout ------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui, s = self.server.gui, self.session
        r = s.radius
        self.md_state = gui.add_markdown("")
        with gui.add_folder("Probe"):
            self.mode = gui.add_button_group("Mode", ("poke", "stroke"))
            self.mode.value = "poke"
            self.b_poke = gui.add_button(
                "Poke along the handle", hint="the handle's -z axis, through its centre"
            )
            self.b_centre = gui.add_button("Poke towards the centre")
            self.b_random = gui.add_button("Random poke")
            self.b_stroke = gui.add_button("Stroke to the handle", hint="move-and-slide to the handle")
        with gui.add_folder("Show"):
            self.c_object = gui.add_checkbox("Object", True, hint="off: the concealed setting")
            self.c_free = gui.add_checkbox("Free space", False)
            self.c_variance = gui.add_checkbox("Variance (cells > 0.5)", False)
            self.c_surface = gui.add_checkbox("Live uGPIS surface", False)
        with gui.add_folder("FIST-D"):
            self.b_surface = gui.add_button("Reconstruct surface")
            self.b_recognise = gui.add_button("Recognise")
            self.b_grasp = gui.add_button("Plan grasp and try it")
            self.b_replay = gui.add_button("Replay the trial")
            self.md_result = gui.add_markdown("")
        with gui.add_folder("Session"):
            self.t_name = gui.add_text("Name", "session")
            self.b_save = gui.add_button(
                "Save session", hint="test-set .npz, a .glb scene and a Minari dataset"
            )
            self.b_reset = gui.add_button("New episode")
        self.handle = self.server.scene.add_transform_controls(
            "/handle", scale=0.4 * r, position=tuple(s.probe), wxyz=_look_at_centre(s.probe)
        )
        self.handle.on_drag_end(lambda _: self._on_release())
        for button, action in [
            (self.b_poke, self.poke_along_handle),
            (self.b_centre, lambda: self.session.poke_towards_centre(self._handle_position())),
            (self.b_random, self.random_poke),
            (self.b_stroke, lambda: self.session.stroke_to(self._handle_position())),
            (self.b_surface, self.show_surface),
            (self.b_recognise, self.recognise),
            (self.b_grasp, self.plan_grasp),
            (self.b_replay, self.replay),
            (self.b_save, self.save),
            (self.b_reset, self.new_episode),
        ]:
            button.on_click(lambda _, act=action: self._run(act))
        for box in (self.c_object, self.c_free, self.c_variance, self.c_surface):
            box.on_update(lambda _: self._run(lambda: None))
        self._rng = np.random.default_rng(self.session.seed)

    def _handle_position(self) -> np.ndarray:
        return np.asarray(self.handle.position, np.float64)

    def _on_release(self) -> None:
        if self.mode.value == "stroke":
            self._run(lambda: self.session.stroke_to(self._handle_position()))

    def _run(self, action) -> None:
        """Runs a user action; an error is shown on the page, and the session goes on."""
        with self.lock:
            try:
                out = action()
                self.status = out if isinstance(out, str) else "ready"
            except (ValueError, RuntimeError) as e:
                self.status = f"**not done:** {e}"
            self.redraw()

    # -- actions -----------------------------------------------------------------------------

    def poke_along_handle(self) -> int:
        d = _rotate(self.handle.wxyz, np.array([0.0, 0.0, -1.0]))
        return self.session.poke(self._handle_position(), d)

    def random_poke(self) -> int:
        u = self._rng.normal(size=3)
        return self.session.poke_towards_centre(u / np.linalg.norm(u) * self.session.radius)

    def show_surface(self) -> str:
        surf = self.session.surface()
        if surf is None:
            return "the surface needs at least 4 contacts"
        self._extra["/surface"] = self.server.scene.add_mesh_simple(
            "/surface", surf.vertices, surf.faces, color=SURFACE, opacity=0.6, side="double"
        )
        return f"uGPIS surface: {len(surf.faces)} triangles"

    def recognise(self) -> str:
        t = time.perf_counter()
        r = self.session.recognise()
        if r is None:
            self.md_result.content = "**Recogniser:** needs at least 3 distinct contacts"
            return "ready"
        verdict = "recognised" if r.success else "not recognised (uGPIS would be used)"
        self.md_result.content = (
            f"**Recogniser:** {r.object_id} — {verdict}; Eq. 1 loss {r.loss:.2e}, scale {r.scale:.2f} "
            f"({time.perf_counter() - t:.1f} s)"
        )
        return "ready"

    def plan_grasp(self) -> str:
        plan = self.session.plan_grasp()
        scene = self.server.scene
        if plan.grasp is None:
            self.md_result.content = f"**Grasp:** none found ({plan.path} path)"
            return "ready"
        g = plan.grasp
        self._extra["/grasp/frame"] = scene.add_frame(
            "/grasp/frame",
            axes_length=0.04,
            axes_radius=0.002,
            position=tuple(g.pose[:3]),
            wxyz=_wxyz(g.pose[3:]),
        )
        self._extra["/grasp/contacts"] = scene.add_point_cloud(
            "/grasp/contacts", np.asarray(g.contacts), (255, 230, 0), point_size=0.008, point_shape="circle"
        )
        self._extra["/grasp/closing"] = scene.add_line_segments(
            "/grasp/closing", np.asarray(g.contacts)[None], (255, 230, 0), thickness=0.002
        )
        if plan.trial is not None:
            # The replay: a copy of the object moves through the trial's poses (0.02 s apart).
            self._last_trial = plan.trial
            m = self.session.mesh
            self._extra["/grasp/after"] = scene.add_mesh_simple(
                "/grasp/after",
                m.vertices,
                m.faces,
                color=(240, 200, 80),
                opacity=0.5,
                position=tuple(plan.trial.final_pose[:3]),
                wxyz=_wxyz(plan.trial.final_pose[3:]),
            )
            self.replay()
        outcome = "collides with the object" if plan.collides else ("held" if plan.success else "dropped")
        on = f"the registered {plan.recognised}" if plan.path == "model" else "the uGPIS surface"
        self.md_result.content = (
            f"**Grasp** on {on}: {plan.candidates} candidates, best score {g.score:.2f}; trial: **{outcome}**"
        )
        return "ready"

    def replay(self, speed: float = 0.5) -> str:
        """Replays the last trial: the object's copy moves through the trial's poses, at ``speed``
        times real time, in a thread of its own (the page stays live)."""
        trial, handle = getattr(self, "_last_trial", None), self._extra.get("/grasp/after")
        if trial is None or handle is None:
            return "no trial to replay: plan a grasp first"
        poses = np.asarray(trial.trajectory)

        def run() -> None:
            for pose in poses:
                handle.position = tuple(pose[:3])
                handle.wxyz = _wxyz(pose[3:])
                time.sleep(0.02 / speed)

        threading.Thread(target=run, daemon=True).start()
        return f"replaying the trial ({len(poses)} poses, {0.02 * len(poses):.1f} s simulated)"

    def save(self) -> str:
        name = self.t_name.value.strip() or "session"
        npz = self.session.save_observation(self.out_dir / f"{name}.npz")
        from fistd.export import save_episode

        save_episode(
            self.out_dir / f"{name}.glb", self.session, surface=self._extra.get("/surface") is not None
        )
        dataset_id = f"fistd/{name}-v0"
        import minari

        if dataset_id in minari.list_local_datasets():
            minari.delete_dataset(dataset_id)  # saving again replaces the session's dataset
        self.session.save_minari(dataset_id)
        return f"saved `{npz}`, `{name}.glb` and Minari dataset `{dataset_id}`"

    def new_episode(self) -> str:
        self.session.reset(self.session.seed + 1)
        for handle in self._extra.values():
            handle.remove()
        self._extra.clear()
        self.md_result.content = ""
        self._draw_object()
        return f"new episode (seed {self.session.seed})"

    # -- drawing -----------------------------------------------------------------------------

    def _draw_object(self) -> None:
        self.object = draw_object(self.server.scene, self.session.mesh, self.session.info["object_pose"])
        r = self.session.radius
        circle = np.linspace(0, 2 * np.pi, 65)
        ring = np.stack([np.cos(circle), np.sin(circle), 0 * circle], 1) * r
        self.server.scene.add_line_segments(
            "/workspace", np.stack([ring[:-1], ring[1:]], 1), (150, 150, 150), thickness=0.001
        )

    def redraw(self) -> None:
        s, scene = self.session, self.server.scene
        c = s.cloud()
        pts = c["points"]
        self.object.visible = self.c_object.value
        draw_touches(scene, c, s.probe, s.env.probe_radius)
        # Hidden layers are sent empty rather than whole.
        free = c["free"] if self.c_free.value else np.zeros((0, 3))
        scene.add_point_cloud("/free", free, FREE, point_size=0.0015)
        cells, var = s.variance_cells()
        hot = cells[var > 0.5] if self.c_variance.value else np.zeros((0, 3))
        scene.add_point_cloud("/variance", hot, (170, 90, 220), point_size=0.004)
        if self.c_surface.value and len(pts) >= 4:
            self.show_surface()
        self.md_state.content = (
            f"**{s.object_id}**, episode seed {s.seed} — touches **{s.touches}**, contacts "
            f"**{s.info['n_contacts']}**, coverage {100 * s.info['coverage']:.1f} %, remaining "
            f"variance {var.mean():.3f}\n\n{top5_table(s.top5())}\n{self.status}"
        )

    def serve_forever(self) -> None:
        print(f"fistd explore: open {self.url} in a browser (Ctrl-C stops)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.server.stop()


class EnvViewer:
    """``render_mode="human"``: a viser page that shows an env's episode as it is stepped (the
    object, the probe, contacts with normals, the classifier's top 5), updated on every
    ``render()``. The URL is printed when the viewer starts (``render_options["port"]``, default
    any free port on 127.0.0.1)."""

    def __init__(self, env: Any, port: int = 0) -> None:
        import viser

        self.env = env
        self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        r = env.workspace_radius
        cam = self.server.initial_camera
        cam.up, cam.look_at, cam.near = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.001
        cam.position = (1.7 * r, -1.7 * r, 1.2 * r)
        self.md = self.server.gui.add_markdown("")
        self._pose: tuple | None = None
        self.frames = 0
        print(f"fistd viewer: open {self.url} in a browser", flush=True)

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def update(self) -> None:
        env, scene = self.env, self.server.scene
        obs, info = env._last
        pose = tuple(float(v) for v in info["object_pose"])
        if pose != self._pose:  # a new episode: the object moved
            draw_object(scene, env.current_mesh(), pose, bool(env.render_options.get("show_object", True)))
            self._pose = pose
        probe = np.asarray(obs["probe"], np.float64) * env.workspace_radius
        draw_touches(scene, env.tactile_cloud(), probe, env.probe_radius)
        table = top5_table(info.get("top5", []))
        self.md.content = (
            f"**{info['object_id']}** — touches **{info['touches']}**, contacts **{info['n_contacts']}**, "
            f"coverage {100 * info['coverage']:.1f} %" + (f"\n\n{table}" if table else "")
        )
        self.frames += 1

    def close(self) -> None:
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    import argparse

    from fistd.text import plain

    ap = argparse.ArgumentParser(prog="fistd explore", description=plain(__doc__.split("\n\n")[0]))
    ap.add_argument("--object", default="025_mug", help="YCB id (default 025_mug)")
    ap.add_argument("--seed", type=int, default=0, help="episode seed: the object's pose (default 0)")
    ap.add_argument(
        "--port",
        type=int,
        default=8080,
        help="port on 127.0.0.1 (default 8080; a busy port moves to the next free one: see the printed URL)",
    )
    ap.add_argument("--out", type=Path, default=Path("fistd-sessions"), help="where sessions are saved")
    ap.add_argument(
        "--screenshot",
        type=Path,
        default=None,
        help="instead of serving: open the page in headless Chromium (Playwright), poke --pokes "
        "times, reconstruct the surface, save a picture of the page here and exit",
    )
    ap.add_argument("--pokes", type=int, default=24, help="pokes before --screenshot (default 24)")
    ap.add_argument("--concealed", action="store_true", help="start with the object hidden")
    a = ap.parse_args(argv)
    port = a.port
    if a.screenshot is not None and port == 8080:
        port = 0
    app = ExploreApp(SamplingSession(a.object, seed=a.seed), port=port, out_dir=a.out)
    if a.concealed:
        app.c_object.value = False
        app.redraw()
    if a.screenshot is not None:
        try:
            screenshot(app, a.screenshot, a.pokes)
        finally:
            app.server.stop()
        print(f"wrote {a.screenshot}")
        return 0
    app.serve_forever()
    return 0


def screenshot(app: ExploreApp, path: Path, pokes: int) -> None:
    """The page as a person sees it after ``pokes`` random pokes and a surface reconstruction, in
    headless Chromium (Debian's ``chromium``; Playwright drives it)."""
    import shutil

    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise RuntimeError("--screenshot needs Chromium on PATH (Debian: apt-get install chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=exe, args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(app.url)
        page.get_by_role("button", name="Random poke").wait_for(timeout=60_000)
        for _ in range(pokes):
            app._run(app.random_poke)
        app._run(app.show_surface)
        page.get_by_text(f"touches {pokes}", exact=False).wait_for(timeout=60_000)
        close = page.get_by_role("button", name="Close")  # the software-WebGL notice, if shown
        if close.count():
            close.first.click()
        time.sleep(2.0)  # three.js draws the new nodes
        page.screenshot(path=str(path))
        browser.close()


if __name__ == "__main__":
    raise SystemExit(main())
