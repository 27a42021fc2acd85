"""``TactileExploreVectorEnv``: N tactile exploration envs stepped together in Rust.

``gym.make_vec("fistd/TactileExplore-v0", num_envs=N, **kwargs)`` returns it (the env's
``vector_entry_point``). One batch step sends the N actions to the Rust core, which steps the N
episodes in parallel over the cores with the GIL released (EnvPool-style), and returns stacked
arrays; nothing is pickled or sent between processes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from fistd.envs.tactile_explore import TactileExploreEnv, frame_options, positive_int

_MODES = {m.value: m for m in AutoresetMode} | {m.name.lower(): m for m in AutoresetMode}


class TactileExploreVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of ``fistd/TactileExplore-v0`` (same arguments, shared meshes,
    classifier and support set) stepped natively.

    Seeding matches N single envs: ``reset(seed=s)`` seeds slot ``i`` with ``s + i`` (a list gives
    one seed per slot) and draws its object and pose exactly as ``TactileExploreEnv.reset(seed=s +
    i)`` would, so slot ``i``'s episodes equal a single env's under the same seed and actions.

    Autoreset (``autoreset_mode``, Gymnasium's ``AutoresetMode``): ``"next_step"`` (default, as
    Gymnasium's own vector envs: the step after an episode ends resets that slot, with reward 0),
    ``"same_step"`` (the slot is reset in the step that ends it; ``info["final_obs"]`` and
    ``info["final_info"]`` hold what the episode ended with) or ``"disabled"`` (reset slots with
    ``reset(options={"reset_mask": mask})``).

    ``max_episode_steps`` (as ``gym.make``'s ``TimeLimit``): each slot's episode is also truncated
    after that many steps; the touch budget stays ``max_touches`` (what ``budget`` observes and
    when the end-of-episode rewards are paid).

    ``reset(options=...)``: ``object_id`` (one id for every reset slot, or a sequence of ids or
    None, one per slot) and ``reset_mask``.

    ``info`` (arrays over slots, each with its ``_key`` mask; the single env's keys):
    ``object_id``, ``object_pose``, ``n_contacts``, ``coverage``, ``touches``,
    ``object_displacement``; with ``table=True`` ``table_height``; with a classifier
    ``confidence``, ``correct`` and ``in_top5`` (a slot's ranked list: :meth:`top5`);
    ``grasp_success`` in the slots whose grasp was tried this step.
    """

    def __init__(self, num_envs: int = 1, autoreset_mode: str | AutoresetMode = "next_step", **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        mode = (
            autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else _MODES.get(str(autoreset_mode))
        )
        if mode is None:
            raise ValueError(
                f"autoreset_mode must be one of 'next_step', 'same_step', 'disabled', got {autoreset_mode!r}"
            )
        steps = kwargs.pop("max_episode_steps", None)
        #: TimeLimit's limit, counted per slot (None: episodes end at the touch budget only).
        self.max_episode_steps = None if steps is None else positive_int("max_episode_steps", steps)
        render_mode = kwargs.pop("render_mode", None)
        if render_mode not in (None, "rgb_array"):
            # one browser viewer shows one episode: render a single env in "human" mode instead
            raise ValueError(
                f"render_mode {render_mode!r} is not supported by the vector env; valid: None, 'rgb_array'"
            )
        self._proto = TactileExploreEnv(render_mode=render_mode, **kwargs)
        self._core = self._proto._core.batch(int(num_envs))
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode, "render_modes": ["rgb_array"]}
        self.render_mode = render_mode
        self.object_ids: list[str] = list(self._core.object_ids)
        self._ids = np.array(self.object_ids)
        self.single_observation_space = self._proto.observation_space
        self.single_action_space = self._proto.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._steps = np.zeros(self.num_envs, dtype=np.int64)  # steps of each slot's episode
        self._started = False

    # -- seeding and resets -------------------------------------------------------------------------

    def _draw(self, slot: int, object_id: str | None = None) -> tuple[int, int]:
        """The object index and pose seed slot ``slot`` starts its next episode with, drawn as
        ``TactileExploreEnv.reset`` draws them."""
        rng = self._rngs[slot]
        if object_id is not None:
            if object_id not in self.object_ids:
                raise KeyError(f"object_id {object_id!r} is not a candidate; valid: {self.object_ids}")
            index = self.object_ids.index(object_id)
        else:
            index = int(rng.integers(len(self.object_ids)))
        return index, int(rng.integers(2**63))

    def _slot_object_ids(self, object_id: Any) -> list[str | None]:
        """``options["object_id"]`` as one id (or None) per slot, checked before anything is reset."""
        if object_id is None or isinstance(object_id, str):
            ids: list[str | None] = [object_id] * self.num_envs
        else:
            ids = list(object_id)
            if len(ids) != self.num_envs:
                raise ValueError(
                    f"options['object_id'] must be one id or {self.num_envs} ids (or None), got {len(ids)}"
                )
        for i in ids:
            if i is not None and i not in self.object_ids:
                raise KeyError(f"object_id {i!r} is not a candidate; valid: {self.object_ids}")
        return ids

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        options = dict(options or {})
        if self._core is None:
            raise RuntimeError("this vector env is closed; make a new one")
        mask = options.pop("reset_mask", None)
        object_ids = self._slot_object_ids(options.pop("object_id", None))
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; valid: 'reset_mask', 'object_id'")
        if mask is None:
            slots = list(range(self.num_envs))
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)")
            slots = [int(i) for i in np.flatnonzero(mask)]
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {len(seeds)}")
        for i in slots:
            if seeds[i] is not None or not self._started:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        draws = [self._draw(i, object_ids[i]) for i in slots]
        self._core.reset(slots, [d[0] for d in draws], [d[1] for d in draws])
        self._done[slots] = False
        self._steps[slots] = 0
        self._started = True
        return self._core.observations(), self._infos()

    # -- stepping -----------------------------------------------------------------------------------

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._core is None:
            raise RuntimeError("this vector env is closed; make a new one")
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {a.shape}")
        reset_slots: list[int] = []
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            reset_slots = [int(i) for i in np.flatnonzero(self._done)]
        draws = [self._draw(i) for i in reset_slots]
        # The slots write their observations into the returned arrays as they step.
        (rewards, terminated, truncated), obs = self._core.step_observe(
            np.ascontiguousarray(a), reset_slots, [d[0] for d in draws], [d[1] for d in draws]
        )
        if self.max_episode_steps is not None:
            # as TimeLimit: the slots reset at this step's start were not stepped
            stepped = np.ones(self.num_envs, dtype=bool)
            stepped[reset_slots] = False
            self._steps[reset_slots] = 0
            self._steps[stepped] += 1
            truncated = truncated | (stepped & (self._steps >= self.max_episode_steps))
        done = terminated | truncated
        infos = self._infos()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            # As Gymnasium's own vector envs: the ended episodes' last observation and info go to
            # info["final_obs"] / info["final_info"], the rest of info is the new episodes'.
            # The step's arrays already hold the ended episodes' last observations: those rows are
            # copied out, and only the reset slots' new observations are read into them (not
            # every slot's again).
            ended = [int(i) for i in np.flatnonzero(done)]
            final = {k: v[ended] for k, v in obs.items()}
            redraws = [self._draw(i) for i in ended]
            self._core.reset(ended, [d[0] for d in redraws], [d[1] for d in redraws])
            self._steps[ended] = 0
            for k, v in self._core.observations(ended).items():
                obs[k][ended] = v
            ended_infos = infos
            infos = self._infos()
            for j, i in enumerate(ended):
                obs_i = {k: v[j] for k, v in final.items()}
                info_i = {
                    k: v[i]
                    for k, v in ended_infos.items()
                    if not k.startswith("_") and ended_infos["_" + k][i]
                }
                infos = self._add_info(infos, {"final_obs": obs_i, "final_info": info_i}, i)
            done[:] = False
        self._done = done
        return obs, rewards, terminated, truncated, infos

    def _infos(self) -> dict[str, Any]:
        raw = self._core.infos()
        every = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {"object_id": self._ids[raw.pop("object")], "_object_id": every}
        grasp = raw.pop("grasp_success")
        for key, value in raw.items():
            info[key] = value
            info["_" + key] = every
        tried = grasp >= 0
        if tried.any():
            info["grasp_success"] = grasp > 0
            info["_grasp_success"] = tried
        return info

    # -- per-slot details ---------------------------------------------------------------------------

    def tactile_cloud(self, slot: int) -> dict[str, np.ndarray]:
        """Everything slot ``slot`` sensed this episode (as ``TactileExploreEnv.tactile_cloud``)."""
        return self._core.tactile_cloud(int(slot))

    def grasp_attempt(self, slot: int) -> dict[str, Any] | None:
        """Slot ``slot``'s grasp attempt, after the last step of an episode with a grasp reward."""
        return self._core.grasp_attempt(int(slot))

    def top5(self, slot: int) -> list[tuple[str, float]] | None:
        """Slot ``slot``'s five most probable objects, with a classifier."""
        return self._core.top5(int(slot))

    def render(self) -> tuple[np.ndarray, ...] | None:
        """With ``render_mode="rgb_array"``: every slot's frame (as ``TactileExploreEnv.render``)."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        opts = frame_options(self._proto.render_options)
        return tuple(self._core.render(i, opts) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._core = None

    def __repr__(self) -> str:
        return (
            f"TactileExploreVectorEnv(num_envs={self.num_envs}, autoreset_mode={self.autoreset_mode.value})"
        )
