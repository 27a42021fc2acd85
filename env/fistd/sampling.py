"""A person's tactile sampling session (Section IV-A, Fig. 5a): the model behind ``fistd explore``.

A :class:`SamplingSession` holds one episode of ``fistd/TactileExplore-v0`` in which a person mixes
discrete pokes (a line through a point, in a direction) and continuous strokes (the probe dragged
to a target with move-and-slide), and asks what the FIST-D pipeline makes of it: the classifier's
top 5 after every touch, the uGPIS surface and its variance, the recogniser's decision, and a
grasp planned by the framework and tried in physics. It records the session as an observation in
the tactile test set's format (``fistd.recognition.testset``: people can make their own
human-guided test sets as the paper did) and as a Minari dataset (Farama's offline-RL format) for
imitation learning. Everything here works without a browser; :mod:`fistd.explore_ui` draws it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fistd.envs.tactile_explore import TactileExploreEnv
from fistd.policies import poke_through

#: The touch budget of a session: a person stops when they like.
SESSION_TOUCHES = 4096
#: The action modes, by their index in the Minari actions' ``mode`` (see ``minari_spaces``).
MODES = ("poke", "move")


@dataclass
class GraspPlan:
    """The framework's grasp on the session's cloud and its trial on the true object."""

    #: ``"model"`` (recognised: planned on the registered CAD model) or ``"free"`` (uGPIS).
    path: str
    #: The recognised support-set id, or "".
    recognised: str
    #: The top-ranked grasp, or None when none was found.
    grasp: Any
    #: The trial (``fistd.grasp.TrialResult``), or None without a grasp or when it collides.
    trial: Any
    #: Whether the open gripper intersects the true object.
    collides: bool
    #: Grasps that passed Alg. 2.
    candidates: int

    @property
    def success(self) -> bool:
        return self.trial is not None and bool(self.trial.success)


class SamplingSession:
    """One episode sampled by hand.

    Args:
        object_id: a YCB id or a ``fistd.objects.Mesh``.
        seed: the episode's seed (object pose).
        variance_grid: cells per axis of the variance field shown (16).
        **env_kwargs: other ``TactileExploreEnv`` arguments (``probe_radius``, ``max_offset``, ...).
    """

    def __init__(self, object_id: Any = "025_mug", seed: int = 0, variance_grid: int = 16, **env_kwargs: Any):
        kw = (
            dict(
                object_id=object_id,
                action_mode="poke",
                reward={"recognition": 1.0},
                max_touches=SESSION_TOUCHES,
                observe_variance=True,
                variance_grid=variance_grid,
            )
            | env_kwargs
        )
        self.env = TactileExploreEnv(**kw)
        from fistd import objects

        self.mesh = objects.load(object_id) if isinstance(object_id, str) else object_id
        self.seed = int(seed)
        self.object_id: str = self.env.object_ids[0]
        self._recognizer = None
        self.reset(seed)

    # -- the episode -------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        """A new episode (same object, a new pose unless ``seed`` repeats); the record restarts."""
        if seed is not None:
            self.seed = int(seed)
        self.obs, self.info = self.env.reset(seed=self.seed)
        self._first_obs = {k: v.copy() for k, v in self.obs.items()}
        self.record: list[dict[str, Any]] = []

    @property
    def radius(self) -> float:
        """The workspace radius (m): the probe stays inside the sphere of this radius."""
        return self.env.workspace_radius

    @property
    def probe(self) -> np.ndarray:
        """The probe centre, world metres."""
        return np.asarray(self.obs["probe"], np.float64) * self.radius

    @property
    def touches(self) -> int:
        return int(self.info["touches"])

    def _step(self, mode: str, action: np.ndarray) -> int:
        before = self.info["n_contacts"]
        self.obs, reward, terminated, truncated, self.info = self.env.step_as(mode, action)
        self.record.append(
            {
                "mode": mode,
                "action": np.asarray(action, np.float32),
                "reward": reward,
                "terminated": terminated,
                "truncated": truncated,
                "obs": {k: v.copy() for k, v in self.obs.items()},
            }
        )
        return self.info["n_contacts"] - before

    def poke(self, through: np.ndarray, direction: np.ndarray) -> int:
        """A discrete poke along the line through ``through`` (world) travelling along
        ``direction``; the probe enters the workspace where that line does. Returns the contacts
        sensed (0 or 1). A line that misses the workspace sphere raises ``ValueError``."""
        d = np.asarray(direction, np.float64)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-12:
            raise ValueError(f"direction must be a non-zero 3-vector, got {direction!r}")
        side = -d / np.linalg.norm(d)
        p = np.asarray(through, np.float64) / self.radius
        offset = p - (p @ side) * side  # the line's closest approach to the centre, across side
        if np.linalg.norm(offset) > 0.8:
            raise ValueError(
                f"the poke line passes {np.linalg.norm(offset):.2f} R from the centre; pokes reach 0.8 R"
            )
        return self._step("poke", poke_through(side, offset))

    def poke_towards_centre(self, start: np.ndarray) -> int:
        """A poke from ``start`` (world) straight at the workspace centre."""
        s = np.asarray(start, np.float64)
        return self.poke(np.zeros(3), -s)

    def stroke_to(self, target: np.ndarray, max_steps: int = 200) -> int:
        """A continuous stroke: the probe is moved towards ``target`` (world) in steps of at most
        ``max_step`` (1 cm) with move-and-slide, so it slides over the surface it meets. Returns
        the contacts sensed."""
        t = np.asarray(target, np.float64)
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"target must be a finite 3-vector, got {target!r}")
        step = self.env.max_step
        sensed = 0
        for _ in range(max_steps):
            d = t - self.probe
            dist = float(np.linalg.norm(d))
            if dist < 1e-4:
                break
            n = max(1, math.ceil(dist / step))
            moved_from = self.probe
            sensed += self._step("move", (d / n / step).astype(np.float32))
            if np.linalg.norm(self.probe - moved_from) < 1e-5:
                break  # blocked: the surface holds the probe where it is
        return sensed

    # -- what the pipeline makes of it -----------------------------------------------------------

    def cloud(self) -> dict[str, np.ndarray]:
        """Everything sensed (world): ``points``, ``normals``, ``free``."""
        return self.env.tactile_cloud()

    def top5(self) -> list[tuple[str, float]]:
        """The incremental classifier's five most probable objects after the last touch."""
        return list(self.info.get("top5", []))

    def variance_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """The variance field: ``(G³, 3)`` cell centres (world) and their variance in [0, 1]."""
        v = np.asarray(self.obs["variance"], np.float64).ravel()  # (G, G, G) in C order
        g = round(len(v) ** (1 / 3))
        c = (np.arange(g) + 0.5) / g * 2.0 - 1.0
        x, y, z = np.meshgrid(c, c, c, indexing="ij")  # x slowest, z fastest
        centres = np.stack([x.ravel(), y.ravel(), z.ravel()], 1) * self.radius
        return centres, v

    def surface(self, resolution: int = 48):
        """The uGPIS surface of the contacts and free space (a ``SurfaceMesh``), or None with
        fewer than 4 contacts."""
        from fistd.surface import UGPIS

        c = self.cloud()
        if len(c["points"]) < 4:
            return None
        return UGPIS(c["points"], c["free"]).fit().surface(resolution)

    def recognizer(self):
        if self._recognizer is None:
            from fistd.recognition import Recognizer

            self._recognizer = Recognizer()
        return self._recognizer

    def recognise(self):
        """The recogniser's decision (Triangle-Net + registration, ``fistd.Recognizer``) on up to
        512 of the contacts; None with fewer than 3 distinct ones."""
        from fistd.recognition.dataset import downsample

        c = self.cloud()
        p, n = downsample(c["points"], c["normals"], 512, self.seed)
        try:
            return self.recognizer().recognize(p, n)
        except ValueError:
            return None

    def plan_grasp(self) -> GraspPlan:
        """The framework's grasp (recognised → CAD model, else the uGPIS sheet facing the sensed
        free space, as the env plans; ``fistd.table3``) and its trial on the true object at its
        true pose."""
        from fistd import grasp as fg
        from fistd.table3 import framework_grasps

        c = self.cloud()
        if len(c["points"]) < 3:
            return GraspPlan("free", "", None, None, False, 0)
        path, recognised, found = framework_grasps(self.recognizer(), c, self.seed, ugpis_sheet="void")
        if not found:
            return GraspPlan(path, recognised, None, None, False, 0)
        g = found[0]
        mesh, pose = self.mesh, self.info["object_pose"]
        collides = fg.collides(mesh, pose, g)
        trial = None if collides else fg.trial(mesh, pose, g)
        return GraspPlan(path, recognised, g, trial, collides, len(found))

    # -- recording -------------------------------------------------------------------------------

    def save_observation(self, path: str | Path, n_points: int = 512) -> Path:
        """Appends this session to a tactile test set file (``.npz``, the format of
        ``fistd.recognition.testset``; pattern ``"human"``), creating it if needed. Contacts are
        downsampled to ``n_points`` as the paper's test set was (Section IV-B)."""
        from fistd.recognition import testset
        from fistd.recognition.dataset import downsample

        c = self.cloud()
        if len(c["points"]) < 3:
            raise ValueError(f"the session has {len(c['points'])} contacts; an observation needs at least 3")
        p, n = downsample(c["points"], c["normals"], n_points, self.seed)
        path = Path(path)
        rows = testset.load(path) if path.exists() else []
        rows.append(
            {
                "id": self.object_id,
                "pattern": "human",
                "points": p,
                "normals": n,
                "pose": self.info["object_pose"],
            }
        )
        return testset.write(rows, path)

    def minari_spaces(self):
        """Minari's observation and action spaces for a mixed session: the env's observation, and
        ``Dict(mode: Discrete(2) (0 poke, 1 move), poke: Box(4), move: Box(3))``."""
        from gymnasium import spaces

        action = spaces.Dict(
            {
                "mode": spaces.Discrete(2),
                "poke": spaces.Box(-1.0, 1.0, (4,), np.float32),
                "move": spaces.Box(-1.0, 1.0, (3,), np.float32),
            }
        )
        return self.env.observation_space, action

    def save_minari(self, dataset_id: str, author: str | None = None) -> Any:
        """Writes the session as a one-episode Minari dataset ``dataset_id`` (e.g.
        ``"fistd/mug-human-v0"``; Minari's data folder, ``$MINARI_DATASETS_PATH`` or
        ``~/.minari/datasets``) and returns it. Observations, actions (see
        :meth:`minari_spaces`), rewards (the recognition reward), terminations, truncations."""
        import minari
        from minari.data_collector import EpisodeBuffer

        if not self.record:
            raise ValueError("the session has no touches to record")
        obs_space, act_space = self.minari_spaces()
        keys = list(self._first_obs)
        observations = {k: np.stack([self._first_obs[k]] + [r["obs"][k] for r in self.record]) for k in keys}
        zero = {"poke": np.zeros(4, np.float32), "move": np.zeros(3, np.float32)}
        actions = {
            "mode": np.array([MODES.index(r["mode"]) for r in self.record], np.int64),
            "poke": np.stack([r["action"] if r["mode"] == "poke" else zero["poke"] for r in self.record]),
            "move": np.stack([r["action"] if r["mode"] == "move" else zero["move"] for r in self.record]),
        }
        episode = EpisodeBuffer(
            id=0,
            seed=self.seed,
            observations=observations,
            actions=actions,
            rewards=[r["reward"] for r in self.record],
            terminations=[r["terminated"] for r in self.record],
            # A session ends when the person stops: the last step is a truncation.
            truncations=[r["truncated"] for r in self.record[:-1]] + [True],
        )
        with warnings.catch_warnings():
            # Minari advises on metadata (permalink, e-mail, eval env) that a hand session lacks.
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            return minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=[episode],
                observation_space=obs_space,
                action_space=act_space,
                algorithm_name="human (fistd explore)",
                author=author,
                description=f"Tactile sampling of {self.object_id} by hand in fistd explore "
                f"({len(self.record)} touches, {self.info['n_contacts']} contacts).",
            )
