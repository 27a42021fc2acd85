"""Touches as a choice among sides: the agent picks which of ``n`` evenly spread approach sides to
poke next, instead of emitting a continuous poke.

The continuous poke action leaves PPO a Gaussian over approach angles, whose mean moves little
from touch to touch (docs/agents.md: the deterministic continuous policy is far below the
stochastic one). Here the action is ``Discrete(n)``: side ``i`` of a Fibonacci lattice of ``n``
directions (fixed in the world frame; the object's pose is drawn uniformly, so a fixed lattice is
what ``SpreadPokes``' randomly turned one is, in distribution), poked through the workspace
centre. The observation gains ``"sides_used"``, ``(n,)``: 1 for every side already poked this
episode, so a policy can see what it has done; poking a side again repeats the same line and
senses nothing new. A policy that pokes ``n`` distinct sides is a spread episode; the categorical
policy can also choose, from what the contacts and the belief say, which sides to leave out.

Both forms expose ``action_masks()`` (the sides not yet poked), the method sb3-contrib's
``MaskablePPO`` reads, so a masked policy never spends a touch on a repeat
(``agents/train_ppo.py --sides N --maskable``).

    env = SideChoice(gym.make("fistd/TactileExplore-v0", max_touches=16), n_sides=32)
    venv = vec_side_choice(make_sb3_vec_env(16, seed=0, max_touches=16), n_sides=32)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fistd.policies import side_actions

__all__ = ["N_SIDES", "SideChoice", "side_actions", "unused_sides", "vec_side_choice"]

#: Default number of sides: twice the default 16-touch budget, so half of them are left out.
N_SIDES = 32


def _with_used_space(space: spaces.Dict, n: int) -> spaces.Dict:
    if "sides_used" in space.spaces:
        raise ValueError("the observation already has a 'sides_used' key; wrap the env once")
    return spaces.Dict(dict(space.spaces) | {"sides_used": spaces.Box(0.0, 1.0, (n,), np.float32)})


def unused_sides(used: np.ndarray) -> np.ndarray:
    """The action mask of ``sides_used`` rows (``(n,)`` or ``(k, n)``): True for a side not yet
    poked. A row whose sides are all used allows every side again (a budget above ``n``), so a
    mask never leaves a policy without a valid action."""
    free = np.asarray(used) < 0.5
    return free | ~free.any(axis=-1, keepdims=True)


def _side(action: Any, n: int) -> int:
    a = np.asarray(action).reshape(-1)
    if a.size != 1 or not np.isfinite(x := float(a[0])) or not x.is_integer():
        raise ValueError(f"a side action is one integer in [0, {n}), got {action!r}")
    i = int(x)
    if not 0 <= i < n:
        raise ValueError(f"side {i} is out of range; valid: 0..{n - 1}")
    return i


class SideChoice(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A ``fistd/TactileExplore-v0`` env (poke mode) whose action is the index of the side to poke
    (module doc). Deterministic per seed as the env is: the sides are fixed."""

    def __init__(self, env: gym.Env, n_sides: int = N_SIDES) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, n_sides=n_sides)
        gym.Wrapper.__init__(self, env)
        if getattr(env.unwrapped, "action_mode", "poke") != "poke":
            raise ValueError("SideChoice chooses pokes: the env needs action_mode='poke'")
        self.actions = side_actions(n_sides)
        self.n_sides = int(n_sides)
        self.action_space = spaces.Discrete(self.n_sides)
        self.observation_space = _with_used_space(env.observation_space, self.n_sides)
        self.used = np.zeros(self.n_sides, np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.used = np.zeros(self.n_sides, np.float32)
        return obs | {"sides_used": self.used.copy()}, info

    def step(self, action):
        i = _side(action, self.n_sides)
        obs, r, term, trunc, info = self.env.step(self.actions[i])
        self.used[i] = 1.0
        return obs | {"sides_used": self.used.copy()}, r, term, trunc, info

    def action_masks(self) -> np.ndarray:
        """``(n_sides,)`` bool: the sides not yet poked this episode (:func:`unused_sides`)."""
        return unused_sides(self.used)


def vec_side_choice(venv, n_sides: int = N_SIDES):
    """The SB3 ``VecEnv`` ``venv`` (pokes) with side actions; terminal observations in the infos
    get the finished episode's ``sides_used``, so a truncated episode's value bootstrap sees it."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    table = side_actions(n_sides)
    n = int(n_sides)

    class VecSideChoice(VecEnvWrapper):
        def __init__(self) -> None:
            if venv.get_attr("action_mode")[0] != "poke":
                raise ValueError("vec_side_choice chooses pokes: the envs need action_mode='poke'")
            super().__init__(
                venv,
                observation_space=_with_used_space(venv.observation_space, n),
                action_space=spaces.Discrete(n),
            )
            self.used = np.zeros((venv.num_envs, n), np.float32)

        def reset(self):
            obs = self.venv.reset()
            self.used[:] = 0.0
            return obs | {"sides_used": self.used.copy()}

        def step_async(self, actions: np.ndarray) -> None:
            idx = [_side(a, n) for a in np.asarray(actions).reshape(self.num_envs, -1)]
            self.used[np.arange(self.num_envs), idx] = 1.0
            self.venv.step_async(table[idx])

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for i in np.flatnonzero(dones):
                if "terminal_observation" in infos[i]:
                    infos[i]["terminal_observation"] = infos[i]["terminal_observation"] | {
                        "sides_used": self.used[i].copy()
                    }
                self.used[i] = 0.0
            return obs | {"sides_used": self.used.copy()}, rewards, dones, infos

        # MaskablePPO asks a VecEnv for ``env_method("action_masks")``; the masks live here, not
        # in the wrapped envs, so these two answer for that method and forward everything else.
        def has_attr(self, attr_name: str) -> bool:
            return attr_name == "action_masks" or self.venv.has_attr(attr_name)

        def env_method(self, method_name: str, *args, indices=None, **kwargs):
            if method_name != "action_masks":
                return self.venv.env_method(method_name, *args, indices=indices, **kwargs)
            return list(unused_sides(self.used[list(self._get_indices(indices))]))

    return VecSideChoice()
