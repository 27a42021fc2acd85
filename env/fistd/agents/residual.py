"""Residual policy learning on the spread schedule: the agent corrects ``SpreadPokes`` instead of
choosing every poke from scratch.

Each episode draws the scripted schedule ``SpreadPokes`` uses — ``max_touches`` evenly spread
approach sides (a Fibonacci lattice), turned by a random rotation and shuffled — and the agent's
action is a correction to the next poke of it: ``a[0:2]`` tilt the approach side by up to
``tilt`` radians along two tangents of the sphere, ``a[2:4]`` offset the aim across the approach
side by up to ``aim`` (the env's aim units, shares of its reach). The observation gains
``"plan"``, the unit vector of the next scheduled side (zeros once the budget is spent), so the
policy knows what it corrects. With a zero action the episode is exactly a ``SpreadPokes``
episode, which is where a policy with zero mean starts.

This is residual policy learning (Silver et al., 2018, "Residual Policy Learning";
Johannink et al., 2019, "Residual Reinforcement Learning for Robot Control"): the scripted policy
supplies the coverage that PPO's mean action does not (docs/agents.md), and training searches the
corrections near it.

    env = SpreadResidual(gym.make("fistd/TactileExplore-v0", max_touches=16))
    venv = VecSpreadResidual(make_sb3_vec_env(16, seed=0, max_touches=16), seed=0)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fistd.policies import poke_action, spread_sides

#: Default largest tilt of the approach side (rad) and aim offset (env aim units).
TILT = 0.35
AIM = 0.1
#: Mixed into a reset seed so the schedule's stream differs from the env's own.
_SCHEDULE_STREAM = 0x5EED


def _check_scales(tilt: float, aim: float) -> None:
    if not (np.isfinite(tilt) and 0.0 <= tilt <= np.pi / 2):
        raise ValueError(f"tilt must be in [0, pi/2] rad, got {tilt}")
    if not (np.isfinite(aim) and 0.0 <= aim <= 1.0):
        raise ValueError(f"aim must be in [0, 1] (the env's aim units), got {aim}")


class SideSchedule:
    """One episode's spread schedule, ``SpreadPokes``' sides, and where in it the episode is;
    subclasses decode their actions onto it (:class:`SpreadSchedule`,
    ``fistd.agents.aim.AimSchedule``)."""

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"the touch budget must be at least 1, got {n}")
        self.n = int(n)
        self.dirs = spread_sides(self.n, np.random.default_rng(_SCHEDULE_STREAM))
        self.i = 0

    def start(self, rng: np.random.Generator) -> None:
        """A new episode: the schedule ``SpreadPokes.reset`` would draw from ``rng``."""
        self.dirs = spread_sides(self.n, rng)
        self.i = 0

    def plan(self) -> np.ndarray:
        """The next scheduled approach side (unit vector), zeros when the schedule is spent."""
        if self.i >= self.n:
            return np.zeros(3, np.float32)
        return self.dirs[self.i].astype(np.float32)


class SpreadSchedule(SideSchedule):
    """One episode's spread schedule and the decoding of residual actions onto it."""

    def __init__(self, n: int, tilt: float = TILT, aim: float = AIM) -> None:
        _check_scales(tilt, aim)
        super().__init__(n)
        self.tilt, self.aim = float(tilt), float(aim)

    def decode(self, action: np.ndarray) -> np.ndarray:
        """The env action of the next poke corrected by ``action`` (4 values in [-1, 1]); advances
        the schedule. Past the budget the last side is reused (the env ends the episode anyway)."""
        a = np.asarray(action, np.float64).reshape(-1)
        if a.shape != (4,) or not np.all(np.isfinite(a)):
            raise ValueError(f"a residual action is 4 finite values in [-1, 1], got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        d = self.dirs[min(self.i, self.n - 1)]
        self.i += 1
        t1, t2 = _tangents(d)
        v = self.tilt * (a[0] * t1 + a[1] * t2)
        angle = float(np.linalg.norm(v))
        if angle > 0.0:  # rotate d by `angle` towards v: a geodesic step on the sphere
            d = np.cos(angle) * d + np.sin(angle) * v / angle
        return poke_action(d, (self.aim * a[2], self.aim * a[3]))


def _tangents(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to ``d`` and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(d, helper)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(d, t1)


def _with_plan_space(space: spaces.Dict) -> spaces.Dict:
    if "plan" in space.spaces:
        raise ValueError("the observation already has a 'plan' key; wrap the env once")
    return spaces.Dict(dict(space.spaces) | {"plan": spaces.Box(-1.0, 1.0, (3,), np.float32)})


class SpreadResidual(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A ``fistd/TactileExplore-v0`` env whose actions correct the spread schedule (module doc).

    The schedule is seeded by ``reset(seed=...)`` (its own stream, not the env's), so an episode is
    deterministic per seed; ``reset()`` without a seed continues the stream.
    """

    def __init__(self, env: gym.Env, tilt: float = TILT, aim: float = AIM) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, tilt=tilt, aim=aim)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if getattr(base, "action_mode", "poke") != "poke":
            raise ValueError("SpreadResidual corrects pokes: the env needs action_mode='poke'")
        self.schedule = SpreadSchedule(int(base.max_touches), tilt, aim)
        self.observation_space = _with_plan_space(env.observation_space)
        self._rng = np.random.default_rng(_SCHEDULE_STREAM)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng([seed, _SCHEDULE_STREAM])
        self.schedule.start(self._rng)
        return obs | {"plan": self.schedule.plan()}, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(self.schedule.decode(action))
        return obs | {"plan": self.schedule.plan()}, r, term, trunc, info


def vec_spread_residual(venv, seed: int = 0, tilt: float = TILT, aim: float = AIM):
    """The SB3 ``VecEnv`` ``venv`` (pokes, ``max_touches`` as in its envs) with residual actions;
    slot ``i``'s schedules come from the stream ``(seed, i)``. Terminal observations in the infos
    get a zero plan, so the value bootstrap of a truncated episode sees the same keys."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class VecSpreadResidual(VecEnvWrapper):
        def __init__(self) -> None:
            n = int(venv.get_attr("max_touches")[0])
            mode = venv.get_attr("action_mode")[0]
            if mode != "poke":
                raise ValueError("vec_spread_residual corrects pokes: the envs need action_mode='poke'")
            super().__init__(venv, observation_space=_with_plan_space(venv.observation_space))
            self.schedules = [SpreadSchedule(n, tilt, aim) for _ in range(venv.num_envs)]
            self.rngs = [np.random.default_rng([seed, i, _SCHEDULE_STREAM]) for i in range(venv.num_envs)]

        def _plans(self) -> np.ndarray:
            return np.stack([s.plan() for s in self.schedules])

        def reset(self):
            obs = self.venv.reset()
            for s, rng in zip(self.schedules, self.rngs, strict=True):
                s.start(rng)
            return obs | {"plan": self._plans()}

        def step_async(self, actions: np.ndarray) -> None:
            self.venv.step_async(
                np.stack([s.decode(a) for s, a in zip(self.schedules, actions, strict=True)])
            )

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for i in np.flatnonzero(dones):
                self.schedules[i].start(self.rngs[i])
                if "terminal_observation" in infos[i]:
                    infos[i]["terminal_observation"] = infos[i]["terminal_observation"] | {
                        "plan": np.zeros(3, np.float32)
                    }
            return obs | {"plan": self._plans()}, rewards, dones, infos

    return VecSpreadResidual()
