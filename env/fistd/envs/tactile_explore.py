"""``fistd/TactileExplore-v0``: learn where to touch an object you cannot see."""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fistd import _core, objects

ObjectSpec = str | objects.Mesh
#: The keys ``render_options`` takes (src/render/scene.rs).
RENDER_OPTIONS = {
    "width",
    "height",
    "show_object",
    "show_normals",
    "show_free",
    "show_variance",
    "azimuth",
    "elevation",
    "orbit_per_touch",
    "port",  # render_mode="human": the viewer's port
}


#: Named sensor models for ``contact_noise``: ``(position_m, normal_deg, miss_rate)``.
#: ``"insight"``: the thumb-sized vision-based haptic sensor Insight (Sun, Kuchenbecker and Martius,
#: "A soft thumb-sized vision-based sensor with accurate all-round force perception", Nature
#: Machine Intelligence 2022, arXiv:2111.05934): spatial resolution 0.4 mm and force-direction
#: accuracy about 5° over 0.03-2 N, taken as the position and normal noise; its 0.03 N threshold is
#: below the env's 0.5 N touch, so no contact is missed. (The force direction is the surface normal
#: only for a frictionless touch; docs/environment.md.)
SENSOR_MODELS: dict[str, tuple[float, float, float]] = {"insight": (0.0004, 5.0, 0.0)}


def _contact_noise(spec: str | Sequence[float] | None) -> tuple[float, float, float] | None:
    """``(position_m, normal_deg)``, ``(position_m, normal_deg, miss_rate)`` or a name of
    :data:`SENSOR_MODELS`, as three floats."""
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec not in SENSOR_MODELS:
            raise ValueError(
                f"unknown sensor model {spec!r} for contact_noise; valid: {sorted(SENSOR_MODELS)}, "
                "or (position_m, normal_deg[, miss_rate])"
            )
        return SENSOR_MODELS[spec]
    try:
        values = [float(v) for v in spec]
    except (TypeError, ValueError):
        values = []
    if len(values) not in (2, 3):
        raise ValueError(
            "contact_noise must be (position_m, normal_deg), (position_m, normal_deg, miss_rate) or a "
            f"sensor model name ({sorted(SENSOR_MODELS)}), got {spec!r}"
        )
    return (values[0], values[1], values[2] if len(values) == 3 else 0.0)


def _flag(name: str, value: Any) -> bool:
    """A bool argument; anything else (``"no"``, ``"False"``, 1.0) is refused rather than read as
    truthy."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {value!r}")


def positive_int(name: str, value: Any) -> int:
    """An integer argument >= 1 (the core checks its upper limits and names them); floats, strings
    and bools are refused rather than truncated."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def frame_options(options: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """``render_options`` as the rasteriser takes them: the viewer's ``port`` dropped, unknown keys
    and sizes that are not positive integers refused (None when nothing is left)."""
    opts = {k: v for k, v in dict(options or {}).items() if k != "port"}
    unknown = set(opts) - RENDER_OPTIONS
    if unknown:
        raise ValueError(f"unknown render_options {sorted(unknown)}; valid: {sorted(RENDER_OPTIONS)}")
    for key in ("width", "height"):
        if key in opts:
            positive_int(f"render_options[{key!r}]", opts[key])
    return opts or None


class TactileExploreEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Tactile exploration of a real YCB object with a spherical probe (FIST-D, Section IV-A).

    ## Description
    A YCB object is fixed in a rapier3d world at an unknown pose. A spherical tactile probe (radius
    5 mm) touches it; each touch senses the contact point, the outward surface normal and the
    free space the probe passed through. The agent decides where to touch.

    ## Action Space
    ``Box(-1, 1, (4,), float32)`` with ``action_mode="poke"`` (default): azimuth ``pi*a[0]`` and
    elevation ``pi/2*a[1]`` of the approach side on the workspace sphere, and an aim offset
    ``(a[2], a[3])`` (clipped to the unit disc, times 0.8 R) in the plane across the approach
    direction. The probe travels straight in until it touches the object or leaves the workspace.

    ``Box(-1, 1, (3,), float32)`` with ``action_mode="move"``: a displacement ``a * max_step``
    (norm clipped to ``max_step``) with move-and-slide, so a probe pushed into the surface slides
    along it and senses continuous contacts.

    Out-of-range actions are clipped to [-1, 1]; NaN or infinite actions raise ``ValueError`` and
    leave the episode as it was.

    ## Observation Space
    A flat ``Dict`` of float32 ``Box`` es. Positions are world coordinates relative to the workspace
    centre (the world origin) divided by the workspace radius R, so they lie in [-1, 1]:

    - ``points`` ``(n_max, 3)``: observed contact points, zero-padded;
    - ``normals`` ``(n_max, 3)``: their unit outward normals (world frame), zero-padded;
    - ``mask`` ``(n_max,)``: 1 for a filled row;
    - ``probe`` ``(3,)``: the probe centre;
    - ``budget`` ``(1,)``: the share of the touch budget used;
    - ``variance`` ``(G, G, G)`` (unless ``observe_variance=False``): where the object is still
      unknown — the posterior variance of uGPIS's occupancy GP (Section III-B) conditioned on the
      sensed points (contacts occupied, free space void), at the cell centres of a G×G×G grid over
      the workspace cube, divided by the prior variance, so in [0, 1]; indexed ``[ix, iy, iz]``.
      It is 1 where nothing was sensed and never rises as touches add data.
    - ``probabilities`` ``(C,)`` (only with ``observe_probabilities=True``): Triangle-Net's current
      probability of each of its C classes (in the weights' order: the 24 of
      ``fistd.recognition.SUPPORT_SET`` for the shipped weights), updated from the new contacts
      every touch — the belief the recognition reward is computed from. Every candidate must be
      in the support set.

    Until ``n_max`` contacts have arrived the buffer holds them all in order; after that it keeps
    a spatially even subset (a new contact replaces one of the closest kept pair when it lies
    farther from the rest than they do). ``tactile_cloud()`` always has everything.

    ## Rewards
    ``reward="coverage"``: the increase in the share of the object's true surface within
    ``coverage_radius`` (1 cm) of some contact.
    ``reward="variance"``: information gain, the drop of the summed variance over the cells inside
    the workspace sphere as a share of their prior sum; >= 0 per step, in [0, 1] per episode.
    ``reward="grasp"``: 0 on every step but the last; there the FIST-D model-free path plans a grasp
    from what was touched (Alg. 2 on the uGPIS surface upsampled to 16,384 points, or on the raw
    contacts with ``grasp_source="raw"``) and tries the top-ranked one on the true object in a
    rapier trial: 1 if it holds, else 0 (also 0 when the open gripper would strike the object).
    With ``grasp_source="model"`` the whole framework of Fig. 2 runs: the contacts are recognised
    against the support set (Triangle-Net's top 5, scaled registration, the calibrated loss
    threshold); a recognised object's CAD model, placed by the registration, is planned on with
    its centre of mass, an unrecognised one goes the uGPIS way.
    ``reward="recognition"``: the change over the step in Triangle-Net's probability of the true
    object, computed incrementally from the new contacts (TANDEM-style); every candidate must be
    in the classifier's support set. ``"log_recognition"``: the change in its log-probability
    (floored at 1e-4). ``"correct"``: 1 at the last step if the true object is strictly the most
    probable. ``"touch_cost"``: -1 per step. ``reward`` may also be a dict of weighted terms, e.g.
    ``{"recognition": 1.0, "correct": 1.0, "grasp": 1.0}``: the step reward is their weighted sum
    (docs/agents.md states each term's episode sum).

    ## Starting State
    The object's orientation is uniform on SO(3) (``random_rotation``) and its centre is offset
    uniformly within ``max_offset`` (2 cm) of the origin. In poke mode the probe waits at the top of
    the workspace sphere; in move mode it starts at a random point on it.

    ## Episode End
    The episode is truncated after ``max_touches`` actions (default 32). With
    ``reward="recognition"`` and a ``confidence_threshold`` it terminates once the probability of
    the true object reaches the threshold.

    ## Arguments
    - ``object_id``: one YCB id (default ``"025_mug"``) or a ``fistd.objects.Mesh``;
    - ``objects``: a list of ids/meshes, or ``"ycb"`` for all 78, sampled uniformly per reset
      (overrides ``object_id``);
    - ``action_mode``: ``"poke"`` or ``"move"``; ``reward``: ``"coverage"``, ``"variance"``,
      ``"grasp"``, ``"recognition"``, ``"log_recognition"``, ``"correct"``, ``"touch_cost"``, or a
      dict of them with weights;
    - ``recognition_rule`` (``"lowest_loss"``, Section III-A, or ``"posterior"``): how
      ``grasp_source="model"`` picks among the registered top 5 — the lowest Eq. 1 loss, or the
      classifier's probability times the registration fit (``fistd.Recognizer.hypotheses``,
      σ = 3 mm; docs/DEVIATIONS.md). The picked candidate's loss still decides acceptance.
    - ``ugpis_sheet`` (``"void"`` or ``"both"``): the grasp path plans on the uGPIS shell's sheet
      that faces the sensed free space (``"void"``), or on the whole surface, as Section III-B
      extracts it (``"both"``: its inner sheet's normals point into the object);
    - ``grasp_source`` (``"ugpis"``, ``"raw"`` or ``"model"``), ``classifier_weights`` (None: the
      shipped ``fistd.recognition.DEFAULT_WEIGHTS``) and ``confidence_threshold`` (None);
    - ``observe_variance`` (True) and ``variance_grid`` (G = 16); ``observe_probabilities``
      (False: the classifier then runs only for a recognition reward);
    - ``contact_noise`` (None: an exact sensor): ``(position_m, normal_deg[, miss_rate])``, the
      standard deviation of each sensed contact coordinate, of the sensed normal's tilt, and the
      probability that a contact is missed (its point then reported as free space); or a sensor
      model of ``SENSOR_MODELS`` by name (``"insight"``: 0.4 mm, 5°, from a real sensor's datasheet
      figures); seeded per episode, applied to everything observed, not to coverage
      (docs/environment.md);
    - ``table`` (False): the object rests on a table instead of floating fixed in space. It is
      dropped in the drawn orientation and settles on a face (rapier: its convex decomposition,
      catalogue mass and inertia, ``table_friction`` 0.5); its centre of mass then sits at the
      drawn horizontal offset, level with the workspace centre, the table top below it. The probe
      cannot pass through the table: pokes come from above (an approach side below the horizon is
      mirrored above it) and a stroke slides on the table top;
    - ``movable`` (False; needs ``table``): the object is a dynamic body that each touch pushes
      along the surface normal with at most ``touch_force`` (0.5 N) while the probe travels
      ``touch_depth`` (2 mm) past first contact (at most 0.2 s); static friction may hold it, or it
      may slide or topple before it comes to rest. Contacts stay where they were sensed (world frame),
      so a moved object makes the cloud inconsistent;
    - ``probe_radius`` (0.005 m), ``max_touches`` (32), ``n_max`` (256), ``max_offset`` (0.02 m),
      ``random_rotation`` (True), ``workspace_radius`` (None: the largest candidate's radius plus
      the offset, a probe diameter and 1 cm), ``max_step`` (0.01 m), ``coverage_radius`` (0.01 m);
    - ``render_mode`` (None, ``"rgb_array"`` or ``"human"``: a browser viewer) and
      ``render_options`` (see :meth:`render`).

    ``info`` holds ``object_id``, ``object_pose`` (x, y, z, qx, qy, qz, qw: object frame to world),
    ``n_contacts``, ``coverage``, ``touches`` and ``object_displacement`` (metres the object's
    centre of mass has moved since reset; 0 unless ``movable``); with ``table`` also
    ``table_height`` (the table top's world z); with a recognition term also ``confidence``,
    ``top5`` (``[(id, probability)]``), ``correct`` and ``in_top5``;
    with ``reward="grasp"``, on the last step, ``grasp_attempt``: a dict
    with ``grasp`` (a ``fistd.grasp.Grasp`` or None), ``trial`` (a ``TrialResult`` or None;
    with ``table=True`` ``table_trial``, a ``TableTrialResult``, instead: the planner drops grasps
    that would dip below the table, as ``fistd.grasp.detect_above_table`` plans, shallow second
    pass for objects lying flat included, and the best one is tried as a pick from the table),
    ``success``, ``collides``, ``candidates``, ``source``, ``cloud_points``, ``failure`` and
    ``recognised`` (the support-set object planned on with ``grasp_source="model"``, else None).
    ``reset(options={"object_id": ...})`` picks a candidate.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(
        self,
        object_id: ObjectSpec = "025_mug",
        objects: Sequence[ObjectSpec] | str | None = None,
        action_mode: str = "poke",
        reward: str | Mapping[str, float] = "coverage",
        probe_radius: float = 0.005,
        max_touches: int = 32,
        n_max: int = 256,
        max_offset: float = 0.02,
        random_rotation: bool = True,
        workspace_radius: float | None = None,
        max_step: float = 0.01,
        coverage_radius: float = 0.01,
        observe_variance: bool = True,
        variance_grid: int = 16,
        observe_probabilities: bool = False,
        grasp_source: str = "ugpis",
        classifier_weights: str | None = None,
        confidence_threshold: float | None = None,
        contact_noise: str | Sequence[float] | None = None,
        table: bool = False,
        movable: bool = False,
        table_friction: float = 0.5,
        touch_force: float = 0.5,
        touch_depth: float = 0.002,
        recognition_rule: str = "lowest_loss",
        ugpis_sheet: str = "void",
        render_mode: str | None = None,
        render_options: Mapping[str, Any] | None = None,
    ) -> None:
        # Kept for pickling (see __getstate__): the arguments, before anything is derived from them.
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; valid: None, 'rgb_array', 'human'"
            )
        from fistd import objects as library

        if objects is None:
            candidates: list[ObjectSpec] = [object_id]
        elif isinstance(objects, str):
            if objects != "ycb":
                raise ValueError(f"objects must be a list of ids or 'ycb', got {objects!r}")
            candidates = list(library.available())
        else:
            candidates = list(objects)
        if not candidates:
            raise ValueError("objects must name at least one object")
        for c in candidates:
            if isinstance(c, str) and c not in library.available():
                library.load(c)  # raises KeyError naming the closest valid ids
        if isinstance(reward, Mapping):
            reward = {str(k): v for k, v in reward.items()}
        elif not isinstance(reward, str):
            raise TypeError(
                f"reward must be a name or a dict of names to weights, got {type(reward).__name__}"
            )
        if classifier_weights is None:  # loaded only when a reward term or the observation needs it
            from fistd.recognition import DEFAULT_WEIGHTS

            classifier_weights = str(DEFAULT_WEIGHTS)
        self._core = _core.ExploreCore(
            candidates,
            ycb_dir=library.ycb_dir(),
            action_mode=action_mode,
            reward=reward,
            probe_radius=float(probe_radius),
            max_touches=positive_int("max_touches", max_touches),
            n_max=positive_int("n_max", n_max),
            max_offset=float(max_offset),
            random_rotation=_flag("random_rotation", random_rotation),
            workspace_radius=None if workspace_radius is None else float(workspace_radius),
            max_step=float(max_step),
            coverage_radius=float(coverage_radius),
            observe_variance=_flag("observe_variance", observe_variance),
            variance_grid=positive_int("variance_grid", variance_grid),
            observe_probabilities=_flag("observe_probabilities", observe_probabilities),
            grasp_source=grasp_source,
            classifier_weights=None if classifier_weights is None else str(classifier_weights),
            confidence_threshold=None if confidence_threshold is None else float(confidence_threshold),
            contact_noise=_contact_noise(contact_noise),
            table=_flag("table", table),
            movable=_flag("movable", movable),
            table_friction=float(table_friction),
            touch_force=float(touch_force),
            touch_depth=float(touch_depth),
            recognition_rule=str(recognition_rule),
            ugpis_sheet=str(ugpis_sheet),
        )
        self.render_mode = render_mode
        self.render_options: dict[str, Any] = dict(render_options or {})
        frame_options(self.render_options)  # refuses bad keys and sizes now, not at the first frame
        self.object_ids: list[str] = self._core.object_ids
        repeated = sorted({i for i in self.object_ids if self.object_ids.count(i) > 1})
        if repeated:
            # an id is how info, reset(options={"object_id": ...}) and current_mesh() tell objects apart
            raise ValueError(
                f"objects must have distinct ids; {repeated} appear more than once "
                "(give custom meshes their own name: fistd.objects.from_arrays(..., name=...))"
            )
        self._candidates = candidates  # ids or meshes, in the order of object_ids
        self.workspace_radius: float = self._core.workspace_radius
        self.probe_radius = float(probe_radius)
        self.max_step = float(max_step)
        #: Touches per episode, and "poke" or "move" (what wrappers such as
        #: ``fistd.agents.residual.SpreadResidual`` build on).
        self.max_touches = int(max_touches)
        self.action_mode = str(action_mode)
        dim = self._core.action_dim
        self.action_space = spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self.observation_space = spaces.Dict(
            {
                key: spaces.Box(low, high, tuple(shape), np.float32)
                for key, shape, low, high in self._core.observation_specs()
            }
        )
        self._started = False
        self._viewer = None  # render_mode="human": the browser viewer, started on first render
        self._last: tuple[dict[str, np.ndarray], dict[str, Any]] | None = None  # its obs and info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if options is None:
            options = {}
        elif not isinstance(options, Mapping):
            raise TypeError(
                f"reset options must be a dict, got {type(options).__name__}; valid keys: 'object_id'"
            )
        unknown = set(options) - {"object_id"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: 'object_id'")
        wanted = options.get("object_id")
        if wanted is not None and wanted not in self.object_ids:
            raise KeyError(f"object_id {wanted!r} is not a candidate; valid: {self.object_ids}")
        # reseeded only once the options are known to be good: a refused reset changes nothing
        super().reset(seed=seed)
        if wanted is not None:
            index = self.object_ids.index(wanted)
        else:
            index = int(self.np_random.integers(len(self.object_ids)))
        pose_seed = int(self.np_random.integers(2**63))
        obs = self._core.reset(index, pose_seed)
        self._started = True
        info = self._info()
        self._show(obs, info)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"the action must have shape {self.action_space.shape}, got {a.shape}")
        obs, reward, terminated, truncated = self._core.step(a.tolist())
        return self._stepped(obs, reward, terminated, truncated)

    def _stepped(self, obs, reward, terminated, truncated):
        info = self._info()
        self._show(obs, info)
        return obs, float(reward), terminated, truncated, info

    def _show(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        """``render_mode="human"`` renders after every reset and step (Gymnasium's convention)."""
        if self.render_mode == "human":
            self._last = (obs, info)
            self.render()

    def step_as(
        self, mode: str, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """:meth:`step` with ``action`` read in ``mode`` (``"poke"``: 4 numbers, ``"move"``: 3),
        whatever this env's ``action_mode``: a person sampling by hand mixes discrete pokes and
        continuous strokes in one episode (Section IV-A; ``fistd explore``). Each counts as one
        touch of the budget."""
        dims = {"poke": 4, "move": 3}
        if mode not in dims:
            raise ValueError(f"mode must be 'poke' or 'move', got {mode!r}")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (dims[mode],):
            raise ValueError(f"a {mode} action must have shape ({dims[mode]},), got {a.shape}")
        obs, reward, terminated, truncated = self._core.step(a.tolist(), mode)
        return self._stepped(obs, reward, terminated, truncated)

    def _info(self) -> dict[str, Any]:
        object_id, pose, n_contacts, coverage = self._core.info()
        info: dict[str, Any] = {
            "object_id": object_id,
            "object_pose": np.array(pose, dtype=np.float64),
            "n_contacts": n_contacts,
            "coverage": coverage,
            "touches": self._core.touches(),
        }
        table_height, info["object_displacement"] = self._core.table_state()
        if table_height is not None:
            info["table_height"] = table_height
        recognition = self._core.recognition()
        if recognition is not None:
            info["confidence"], info["top5"], rank = recognition
            info["correct"] = rank == 0
            info["in_top5"] = rank < 5
        attempt = self._core.grasp_attempt()
        if attempt is not None:
            info["grasp_attempt"] = attempt
        return info

    def render(self) -> np.ndarray | None:
        """With ``render_mode="human"``: updates the browser viewer (``fistd.explore_ui.EnvViewer``,
        started on the first call, its URL printed; ``render_options["port"]``, default any free
        port) and returns None; reset and step render by themselves in this mode.
        With ``render_mode="rgb_array"``: the current episode as an ``(H, W, 3)`` uint8 image,
        drawn by the Rust software rasteriser (no GPU or GL). ``render_options`` (a dict given at
        construction, or set on ``env.unwrapped.render_options``): ``width`` (320), ``height``
        (240), ``show_object`` (True; False shows only what was sensed, as in the concealed
        setting), ``show_normals`` (True), ``show_free`` (False), ``show_variance`` (False),
        ``azimuth`` (0.6 rad), ``elevation`` (0.45 rad), ``orbit_per_touch`` (0: a fixed camera)."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        if self.render_mode == "human":
            if self._viewer is None:
                from fistd.explore_ui import EnvViewer

                self._viewer = EnvViewer(self, port=int(self.render_options.get("port", 0)))
            self._viewer.update()
            return None
        return self._core.render(frame_options(self.render_options))

    def close(self) -> None:
        """Stops the ``render_mode="human"`` viewer, if one was started."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        super().close()

    @property
    def reward_terms(self) -> dict[str, float]:
        """The reward as computed: ``{term: weight}``."""
        return dict(self._core.reward_terms())

    def __copy__(self) -> TactileExploreEnv:
        """A new env with the same arguments and shared (read-only) meshes and classifier, and no
        episode: call ``reset``. Stepping it never affects this env."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._core = self._core.spawn()
        new._viewer = None
        new._last = None
        new._np_random = None
        new._started = False
        # its own render options and spaces (a space's sampling stream is state too)
        new.render_options = copy.deepcopy(self.render_options)
        new.action_space = copy.deepcopy(self.action_space)
        new.observation_space = copy.deepcopy(self.observation_space)
        return new

    def __deepcopy__(self, memo: dict[int, Any]) -> TactileExploreEnv:
        return self.__copy__()

    def __getstate__(self) -> dict[str, Any]:
        """Pickles the constructor's arguments (meshes included: they pickle), the render options
        and the spec, as gymnasium's ``EzPickle`` envs do: an unpickled env is this env made
        afresh, without an episode, so call ``reset``. This is what ``SubprocVecEnv`` and
        ``AsyncVectorEnv`` send to their workers."""
        return {"kwargs": self._init_kwargs, "render_options": self.render_options, "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["kwargs"])
        self.render_options = dict(state["render_options"])
        self.spec = state["spec"]

    def current_mesh(self):
        """The current episode's object as a ``fistd.objects.Mesh`` (object frame;
        ``info["object_pose"]`` places it in the world)."""
        from fistd import objects as library

        if not self._started:
            raise RuntimeError("call reset() before current_mesh()")
        c = self._candidates[self.object_ids.index(self._core.info()[0])]
        return library.load(c) if isinstance(c, str) else c

    def tactile_cloud(self) -> dict[str, np.ndarray]:
        """Everything sensed this episode, world metres: ``points``, ``normals`` (N, 3) and
        ``free`` (M, 3), the probe centres the probe passed through."""
        return self._core.tactile_cloud()

    def variance_points(self) -> dict[str, np.ndarray] | None:
        """The points the ``variance`` observation is conditioned on, world metres: ``contacts``
        (N, 3) and ``free`` (M, 3) (free space thinned at one kernel lengthscale); None when the
        env keeps no variance field."""
        return self._core.variance_points()

    def cast_rays(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ray casts against the current object (world frame): distances (inf on a miss) and
        unit normals facing the origins."""
        return self._core.cast_rays(
            np.ascontiguousarray(origins, np.float64),
            np.ascontiguousarray(directions, np.float64),
            float(min(max_distance, 1e30)),
        )

    def cast_spheres(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf
    ) -> np.ndarray:
        """Casts the probe sphere along rays: distance travelled to first touch (inf on a miss)."""
        return self._core.cast_spheres(
            np.ascontiguousarray(origins, np.float64),
            np.ascontiguousarray(directions, np.float64),
            float(min(max_distance, 1e30)),
        )
