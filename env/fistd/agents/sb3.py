"""A stable-baselines3 ``VecEnv`` over the native batched env: N episodes stepped in Rust in one
call, with SB3's conventions (same-step autoreset, ``terminal_observation`` and
``TimeLimit.truncated`` in the infos).

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from fistd.agents.sb3 import make_sb3_vec_env

    venv = VecMonitor(make_sb3_vec_env(8, seed=0, object_id="025_mug", reward="coverage"))
    PPO("MultiInputPolicy", venv).learn(10_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from fistd.vector import TactileExploreVectorEnv


class TactileExploreSB3VecEnv(VecEnv):
    """``num_envs`` tactile exploration envs as one SB3 ``VecEnv`` (``env_kwargs`` as for
    ``gym.make("fistd/TactileExplore-v0", ...)``). Wrap it in ``VecMonitor`` for episode
    statistics, as SB3's ``make_vec_env`` wraps each env in ``Monitor``."""

    def __init__(self, num_envs: int, **env_kwargs: Any) -> None:
        self.venv = TactileExploreVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        self.render_mode = self.venv.render_mode
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata = self.venv.metadata
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = [int(s) if s is not None else None for s in self._seeds]
        seed: int | list[int | None] | None = None if all(s is None for s in seeds) else seeds
        obs, _ = self.venv.reset(seed=seed, options=self._slot_options())
        self._reset_seeds()
        self._reset_options()
        return obs

    def _slot_options(self) -> dict[str, Any] | None:
        """``set_options``' per-env dicts as the vector env's one dict: ``object_id`` per slot.
        The native reset checks the keys, so an unknown one is refused, not dropped."""
        opts = [dict(o or {}) for o in self._options]
        if not any(opts):
            return None
        return {k: [o.get(k) for o in opts] for k in set().union(*opts)}

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async must come before step_wait")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        infos = _info_list(info, self.num_envs)
        if dones.any():
            fi = info["final_info"]
            for i in np.flatnonzero(dones):
                # SB3 reads an episode's info at its end: the ended episode's, not the new one's.
                infos[i] = {k: _item(v[i]) for k, v in fi.items() if not k.startswith("_") and fi["_" + k][i]}
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv._proto, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"the envs of a {type(self).__name__} share one configuration; cannot set {attr_name}"
        )

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Per-slot methods of ``TactileExploreVectorEnv`` (``tactile_cloud``, ``grasp_attempt``,
        ``top5``) called with each slot index."""
        method = getattr(self.venv, method_name)
        return [method(i, *method_args, **method_kwargs) for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Every slot's frame with ``render_mode="rgb_array"`` (what ``VecVideoRecorder`` reads)."""
        frames = self.venv.render()
        return list(frames) if frames is not None else [None for _ in range(self.num_envs)]


def _item(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _info_list(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """SB3's list of per-env info dicts from Gymnasium's dict of arrays and ``_key`` masks: Python
    scalars for 1-D arrays (one ``tolist`` per key, not one numpy scalar per env), rows otherwise."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    full: dict[int, bool] = {}  # the vector env shares one all-true mask among most keys
    for key, value in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = info["_" + key]
        rows = value.tolist() if isinstance(value, np.ndarray) and value.ndim == 1 else value
        if id(mask) not in full:
            full[id(mask)] = bool(mask.all())
        if full[id(mask)]:
            for d, r in zip(out, rows, strict=True):
                d[key] = r
        else:
            for i in np.flatnonzero(mask):
                out[i][key] = _item(rows[i])
    return out


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any) -> TactileExploreSB3VecEnv:
    """The SB3 ``VecEnv`` of ``num_envs`` native envs, seeded ``seed, seed+1, ...`` at the first
    reset (as ``make_vec_env`` seeds its envs)."""
    venv = TactileExploreSB3VecEnv(num_envs, **env_kwargs)
    if seed is not None:
        venv.seed(seed)
    return venv
