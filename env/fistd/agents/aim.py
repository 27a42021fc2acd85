"""Spread pokes with a learnt aim: the agent keeps ``SpreadPokes``' schedule of approach sides and
decides, poke by poke, where to aim.

Each episode draws the schedule ``SpreadPokes`` uses (``max_touches`` evenly spread sides, turned
by a random rotation and shuffled). The action is ``Discrete(2)``:

- ``0`` (:data:`CENTRE`): the next scheduled side through the workspace centre — exactly
  ``SpreadPokes``' poke, so an agent that always picks it is a spread episode;
- ``1`` (:data:`CONTACTS`): the same side, its line through the centroid of the contacts sensed
  so far (through the centre while there are none);
- ``2`` (:data:`CHECK`, only with ``n_aims=3``): instead of the side, a poke that checks the grasp
  planned on the contacts so far, through where one of its open fingers will go
  (``fistd.agents.grasp_check``); the scheduled side through the centre when there is nothing to
  check. The poke still uses up its slot of the schedule, so the budget and ``plan`` stay spread's.

``aims=("centre", "check")`` offers the centre and the check only (``Discrete(2)``): when to
check is then the whole choice. With ``latch=True`` a check, once chosen, is kept: every later poke
of the episode checks, whatever the action. A grasp planned on raw contacts is freed of a
collision only by checking until its plan stops changing, which one check here and there does not
do; latched, the policy makes one decision an episode, when to start checking, and its reward
says whether that paid (options, Sutton, Precup and Singh 1999, in their simplest form).

Why this choice: grasps planned on raw contacts need 10 of them (``fistd.grasp``), and pokes
through the centre miss thin objects lying off it (the spoon and the knife lose half their grasps
that way, docs/agents.md), while for most objects aiming at the contacts moves the cloud away from
the even cover the classifier and the planner do best on. When to aim where depends on what has
been sensed — the contact count and the touches left, both observed — which is what the policy
learns. The observation gains ``"plan"``, the next scheduled side (zeros once the budget is
spent), as in ``fistd.agents.residual``.

    env = SpreadAim(gym.make("fistd/TactileExplore-v0", max_touches=16))
    venv = vec_spread_aim(make_sb3_vec_env(16, seed=0, max_touches=16), seed=0)
    env = SpreadAim(gym.make("fistd/TactileExplore-v0", max_touches=32), n_aims=3)  # with CHECK

``vec_spread_aim(..., aim_cost=c)`` takes ``c`` off the reward of every poke aimed elsewhere than
the centre (while there are contacts: otherwise every aim is spread's poke). Aiming elsewhere than
spread pokes changes the cloud, and on most objects that change is as likely to lose a grasp as to win one, so
without a cost a policy has no reason to keep spread's aim there; with it, it leaves the even cover
only where that pays more than ``c`` — a regulariser towards the scripted default, as in
KL-regularised RL with a default policy (Galashov et al., ICLR 2019). Training only: the harness
scores the env's reward.

With ``schedule_seed`` the wrapper draws its schedules from one stream across episodes, exactly as
``SpreadPokes(max_touches, seed=schedule_seed)`` does, so the evaluation harness pairs an aim agent
with spread pokes on the same sides (``fistd.agents.evaluation.load_trained``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fistd.agents.grasp_check import FingerCheck
from fistd.agents.residual import SideSchedule, _with_plan_space  # the schedule and "plan" of residual envs
from fistd.policies import AIM_SHARE, poke_action, poke_through, spread_sides

__all__ = [
    "AIMS",
    "CENTRE",
    "CHECK",
    "CONTACTS",
    "AimSchedule",
    "SpreadAim",
    "aimed_poke",
    "resolve_aims",
    "vec_spread_aim",
]

#: The aims, by action index: ``n_aims=2`` (the default) offers the first two, ``n_aims=3`` all.
CENTRE, CONTACTS, CHECK = 0, 1, 2
AIMS = ("centre", "contacts", "check")
#: Largest aim offset (workspace units): the env's aim disc (``fistd.policies.poke_through``).
MAX_OFFSET = AIM_SHARE
#: Mixed into a reset seed so the schedule's stream differs from the env's own.
_SCHEDULE_STREAM = 0xA1A1


def aimed_poke(
    side: np.ndarray, obs: dict[str, np.ndarray], aim: int, check: FingerCheck | None = None
) -> np.ndarray:
    """The poke action from ``side`` with ``aim`` (:data:`CENTRE`, :data:`CONTACTS` or, with the
    episode's ``check``, :data:`CHECK`; read from ``obs``'s masked contacts, workspace units); the
    offset across the side is capped at :data:`MAX_OFFSET`."""
    if aim == CHECK:
        if check is None:
            raise ValueError("the check aim needs the episode's FingerCheck")
        checked = check.poke(obs)
        return poke_action(side) if checked is None else checked
    if aim == CENTRE:
        return poke_action(side)
    m = np.asarray(obs["mask"]) > 0.5
    if not m.any():
        return poke_action(side)
    target = np.asarray(obs["points"], np.float64)[m].mean(axis=0)
    off = target - (target @ side) * side
    n = float(np.linalg.norm(off))
    return poke_through(side, off * (MAX_OFFSET / n) if n > MAX_OFFSET else off)


def resolve_aims(n_aims: Any = 2, aims: Any = None) -> tuple[int, ...]:
    """The aims offered, by action index: the first ``n_aims`` of :data:`AIMS` (2 or 3), or the
    names ``aims`` (distinct, from :data:`AIMS`, ``"centre"`` first: action 0 is always spread's
    poke, which ``aim_cost`` and a centre prior rely on), e.g. ``("centre", "check")``."""
    if aims is None:
        if n_aims not in (2, 3) or isinstance(n_aims, bool):
            raise ValueError(f"n_aims is 2 (centre, contacts) or 3 (and check), got {n_aims!r}")
        return tuple(range(int(n_aims)))
    names = [aims] if isinstance(aims, str) else list(aims)
    if (
        len(names) < 2
        or len(set(names)) != len(names)
        or not set(names) <= set(AIMS)
        or names[0] != AIMS[CENTRE]
    ):
        raise ValueError(
            f"aims are 2 or 3 distinct names of {list(AIMS)}, 'centre' first, e.g. ['centre', 'check']; "
            f"got {aims!r}"
        )
    return tuple(AIMS.index(n) for n in names)


def _aim(action: Any, aims: tuple[int, ...] = (CENTRE, CONTACTS)) -> int:
    a = np.asarray(action).reshape(-1)
    if a.size != 1 or not np.isfinite(x := float(a[0])) or x not in range(len(aims)):
        valid = ", ".join(f"{i} ({AIMS[aim]})" for i, aim in enumerate(aims))
        raise ValueError(f"an aim action is one of {valid}; got {action!r}")
    return aims[int(x)]


class AimSchedule(SideSchedule):
    """One episode's spread schedule and the decoding of aim actions onto it: action ``i`` is the
    aim ``aims[i]`` (default :data:`CENTRE`, :data:`CONTACTS`, and :data:`CHECK` with ``check``, a
    :class:`~fistd.agents.grasp_check.FingerCheck`, which :data:`CHECK` needs)."""

    def __init__(
        self,
        n: int,
        check: FingerCheck | None = None,
        aims: tuple[int, ...] | None = None,
        latch: bool = False,
    ) -> None:
        super().__init__(n)
        self.check = check
        self.aims = aims if aims is not None else resolve_aims(2 if check is None else 3)
        if CHECK in self.aims and check is None:
            raise ValueError("the check aim needs the episode's FingerCheck")
        if latch and CHECK not in self.aims:
            raise ValueError("latch keeps the check aim once chosen: it needs the check among the aims")
        self.latch = bool(latch)
        self.latched = False

    def start(self, rng: np.random.Generator) -> None:
        super().start(rng)
        self.latched = False
        if self.check is not None:
            self.check.reset()

    def decode(self, action: Any, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The env action of the next poke with the aim ``action``, given the observation it is
        chosen on; advances the schedule (past the budget the schedule wraps round, as
        ``SpreadPokes`` does)."""
        aim = _aim(action, self.aims)
        if self.latch:  # once chosen, every later poke of the episode checks
            self.latched = self.latched or aim == CHECK
            aim = CHECK if self.latched else aim
        side = self.dirs[self.i % self.n]
        self.i += 1
        return aimed_poke(side, obs, aim, self.check)


def _check_poke_mode(mode: str, who: str) -> None:
    if mode != "poke":
        raise ValueError(f"{who} aims pokes: the env needs action_mode='poke', got {mode!r}")


class SpreadAim(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A ``fistd/TactileExplore-v0`` env (pokes) whose action is the aim of the next spread poke
    (module doc).

    Without ``schedule_seed`` the schedule of an episode is seeded by ``reset(seed=...)`` (its own
    stream, not the env's), so an episode is deterministic per seed, and ``reset()`` without a
    seed continues the stream. With it, every reset draws the next schedule of one stream seeded
    ``schedule_seed``, the sequence ``SpreadPokes(max_touches, seed=schedule_seed)`` draws.
    ``n_aims=3`` adds the :data:`CHECK` aim (``Discrete(3)``); ``aims`` names the aims instead
    (:func:`resolve_aims`), e.g. ``aims=("centre", "check")``. With ``latch`` the check, once
    chosen, is kept for the rest of the episode (module doc).
    """

    def __init__(
        self,
        env: gym.Env,
        schedule_seed: int | None = None,
        n_aims: int = 2,
        aims: Any = None,
        latch: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, schedule_seed=schedule_seed, n_aims=n_aims, aims=aims, latch=latch
        )
        gym.Wrapper.__init__(self, env)
        _check_poke_mode(getattr(env.unwrapped, "action_mode", "poke"), "SpreadAim")
        offered = resolve_aims(n_aims, aims)
        check = FingerCheck(float(env.unwrapped.workspace_radius)) if CHECK in offered else None
        self.schedule = AimSchedule(int(env.unwrapped.max_touches), check, offered, latch)
        self.action_space = spaces.Discrete(len(offered))
        self.observation_space = _with_plan_space(env.observation_space)
        self._fixed_stream = schedule_seed is not None
        self._rng = np.random.default_rng(schedule_seed if self._fixed_stream else _SCHEDULE_STREAM)
        if self._fixed_stream:  # SpreadPokes draws one schedule in its constructor
            spread_sides(self.schedule.n, self._rng)
        self._obs: dict[str, np.ndarray] | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None and not self._fixed_stream:
            self._rng = np.random.default_rng([seed, _SCHEDULE_STREAM])
        self.schedule.start(self._rng)
        self._obs = obs
        return obs | {"plan": self.schedule.plan()}, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, r, term, trunc, info = self.env.step(self.schedule.decode(action, self._obs))
        self._obs = obs
        return obs | {"plan": self.schedule.plan()}, r, term, trunc, info


def vec_spread_aim(
    venv, seed: int = 0, aim_cost: float = 0.0, n_aims: int = 2, aims: Any = None, latch: bool = False
):
    """The SB3 ``VecEnv`` ``venv`` (pokes) with aim actions (``n_aims=3``: with :data:`CHECK`;
    ``aims`` names them instead, :func:`resolve_aims`; ``latch`` keeps a chosen check);
    slot ``i``'s schedules come from the stream ``(seed, i)``, and ``aim_cost`` is taken off the
    reward of each poke aimed elsewhere than spread's, while there are contacts (module doc).
    Terminal observations in the infos get a zero plan, so the value bootstrap of a truncated
    episode sees the same keys."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    if not (np.isfinite(aim_cost) and aim_cost >= 0.0):
        raise ValueError(f"aim_cost must be a finite number >= 0, got {aim_cost!r}")
    offered = resolve_aims(n_aims, aims)

    class VecSpreadAim(VecEnvWrapper):
        def __init__(self) -> None:
            _check_poke_mode(venv.get_attr("action_mode")[0], "vec_spread_aim")
            super().__init__(
                venv,
                observation_space=_with_plan_space(venv.observation_space),
                action_space=spaces.Discrete(len(offered)),
            )
            n = int(venv.get_attr("max_touches")[0])
            radius = float(venv.get_attr("workspace_radius")[0])
            self.schedules = [
                AimSchedule(n, FingerCheck(radius) if CHECK in offered else None, offered, latch)
                for _ in range(venv.num_envs)
            ]
            self.rngs = [np.random.default_rng([seed, i, _SCHEDULE_STREAM]) for i in range(venv.num_envs)]
            self.obs: dict[str, np.ndarray] | None = None
            self.cost = np.zeros(venv.num_envs)

        def _plans(self) -> np.ndarray:
            return np.stack([s.plan() for s in self.schedules])

        def reset(self):
            self.obs = self.venv.reset()
            for s, rng in zip(self.schedules, self.rngs, strict=True):
                s.start(rng)
            return self.obs | {"plan": self._plans()}

        def step_async(self, actions: np.ndarray) -> None:
            if self.obs is None:
                raise RuntimeError("call reset() before step()")
            acts = np.asarray(actions).reshape(self.num_envs, -1)
            has_contacts = (np.asarray(self.obs["mask"]) > 0.5).any(axis=1)
            self.cost = aim_cost * ((acts[:, 0] != 0) & has_contacts)  # action 0 is the centre
            self.venv.step_async(
                np.stack(
                    [
                        s.decode(a, {k: v[i] for k, v in self.obs.items()})
                        for i, (s, a) in enumerate(zip(self.schedules, acts, strict=True))
                    ]
                )
            )

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for i in np.flatnonzero(dones):  # the slot's obs is already its next episode's first
                self.schedules[i].start(self.rngs[i])
                if "terminal_observation" in infos[i]:
                    infos[i]["terminal_observation"] = infos[i]["terminal_observation"] | {
                        "plan": np.zeros(3, np.float32)
                    }
            self.obs = obs
            return obs | {"plan": self._plans()}, rewards - self.cost.astype(rewards.dtype), dones, infos

    return VecSpreadAim()
