"""Scripted exploration policies: baselines for agents, and the touch patterns behind the demo.

Each policy maps an observation to an action of ``fistd/TactileExplore-v0`` and can be reset.
"""

from __future__ import annotations

import math

import numpy as np

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
#: Aim offsets reach this share of the workspace radius across the approach side (src/env/action.rs).
AIM_SHARE = 0.8


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice), shape (n, 3)."""
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    az = (np.arange(n) * GOLDEN_ANGLE) % (2 * math.pi)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(az), r * np.sin(az), z], axis=1)


def poke_action(direction: np.ndarray, aim: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The poke action approaching from the side ``direction`` points to (towards the centre)."""
    x, y, z = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    az = math.atan2(y, x)
    el = math.asin(max(-1.0, min(1.0, z)))
    return np.array([az / math.pi, el / (math.pi / 2), aim[0], aim[1]], dtype=np.float32)


def side_actions(n_sides: int) -> np.ndarray:
    """The poke actions of the ``n_sides`` sides of a Fibonacci lattice, shape ``(n_sides, 4)``
    (aimed at the centre): the action table of ``fistd.agents.sides`` and of :class:`RandomSides`."""
    if not (isinstance(n_sides, (int, np.integer)) and 2 <= n_sides <= 4096):
        raise ValueError(f"n_sides must be an integer in [2, 4096], got {n_sides!r}")
    return np.stack([poke_action(d) for d in fibonacci_directions(int(n_sides))])


def spread_sides(n: int, rng: np.random.Generator) -> np.ndarray:
    """One episode's schedule of :class:`SpreadPokes`: ``n`` evenly spread approach sides turned by a
    random rotation and shuffled, shape (n, 3), drawn from ``rng``."""
    q = rng.normal(size=4)
    sides = fibonacci_directions(n) @ _quat_matrix(q / np.linalg.norm(q)).T
    rng.shuffle(sides)
    return sides


class SpreadPokes:
    """Pokes from ``n`` evenly spread sides, aimed at the workspace centre, in a seeded random order
    and a random global rotation, so that repeated episodes do not touch the same places."""

    def __init__(self, n: int = 32, seed: int | None = None) -> None:
        self.n = n
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        self._dirs = spread_sides(self.n, self._rng)
        self._i = 0

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        a = poke_action(self._dirs[self._i % self.n])
        self._i += 1
        return a


class MaxVariance:
    """The uncertainty-driven explorer (exploration category 2 of the paper's Section II-A): poke
    along a line through the most uncertain cell of the ``variance`` observation.

    Among the cells inside the workspace sphere whose variance is within ``tolerance`` of the
    largest (early in an episode many cells tie at the prior), it takes the line — over
    ``n_directions`` approach sides spread over the sphere and every tied cell — that crosses the
    most variance on its way from the workspace sphere to the cell, since a poke senses free space
    along its path and stops at the first contact. The action is exact: the poke line passes
    through the cell's centre. Needs an env with ``observe_variance=True``; seeded ties.
    """

    def __init__(
        self, n_directions: int = 64, tolerance: float = 0.02, max_targets: int = 64, seed: int | None = None
    ) -> None:
        if n_directions < 1 or max_targets < 1 or not tolerance >= 0:
            raise ValueError("n_directions and max_targets must be >= 1 and tolerance >= 0")
        self.n_directions = n_directions
        self.tolerance = tolerance
        self.max_targets = max_targets
        self._rng = np.random.default_rng(seed)
        self._grid: tuple[int, np.ndarray, np.ndarray] | None = None
        self.reset()

    def reset(self) -> None:
        q = self._rng.normal(size=4)
        self._dirs = fibonacci_directions(self.n_directions) @ _quat_matrix(q / np.linalg.norm(q)).T

    def _cells(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        if self._grid is None or self._grid[0] != g:
            c = -1.0 + (np.arange(g) + 0.5) * 2.0 / g
            centres = np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1).reshape(-1, 3)
            inside = np.linalg.norm(centres, axis=1) < 1.0 - 1.0 / g
            self._grid = (g, centres, inside)
        return self._grid[1], self._grid[2]

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if "variance" not in obs:
            raise ValueError("MaxVariance needs the variance observation (observe_variance=True)")
        var = np.asarray(obs["variance"], np.float64)
        g = var.shape[0]
        centres, inside = self._cells(g)
        flat = var.reshape(-1)
        top = flat[inside].max()
        cand = np.flatnonzero(inside & (flat >= top - self.tolerance))
        if len(cand) > self.max_targets:
            cand = self._rng.choice(cand, self.max_targets, replace=False)
        best, best_score = None, -1.0
        steps = np.linspace(0.0, 1.0, 2 * g)[:, None]
        for c in centres[cand]:
            u = self._dirs
            cu = u @ c
            across = c[None, :] - cu[:, None] * u
            ok = np.linalg.norm(across, axis=1) <= AIM_SHARE
            if not ok.any():
                continue
            t = -cu + np.sqrt(np.maximum(cu * cu - c @ c + 1.0, 0.0))
            entry = c[None, :] + t[:, None] * u  # on the unit sphere, on the u side
            # Variance summed over samples of each segment entry -> c (nearest cell).
            pts = entry[:, None, :] + steps[None] * (c - entry)[:, None, :]
            idx = np.clip(((pts + 1.0) * g / 2.0).astype(int), 0, g - 1)
            score = var[idx[..., 0], idx[..., 1], idx[..., 2]].sum(axis=1) * np.linalg.norm(c - entry, axis=1)
            score[~ok] = -1.0
            j = int(np.argmax(score))
            if score[j] > best_score:
                best_score, best = score[j], (u[j], across[j])
        if best is None:  # no cell reachable by an aimed line: through the centre from above
            return poke_action(np.array([0.0, 0.0, 1.0]))
        u, q = best
        return poke_through(u, q)


def poke_through(side: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The poke action from the side ``side`` (unit vector towards the entry point) whose line
    passes through ``offset``, a point across ``side`` in workspace units (|offset| <= 0.8),
    inverting the env's action decoding (``src/env/action.rs``)."""
    az = math.atan2(side[1], side[0])
    el = math.asin(max(-1.0, min(1.0, float(side[2]))))
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    e1 = np.cross([0.0, 0.0, 1.0], u)
    n1 = np.linalg.norm(e1)
    e1 = e1 / n1 if n1 > 1e-9 else np.array([1.0, 0.0, 0.0])
    e2 = np.cross(u, e1)
    aim = np.array([offset @ e1, offset @ e2]) / AIM_SHARE
    return np.array([az / math.pi, el / (math.pi / 2), aim[0], aim[1]], dtype=np.float32)


class RimPokes:
    """Pokes along the rim of the aim disc, 0.8 R off the workspace centre, from random sides: the
    policy that (almost) never touches — what an agent learns when touching does not pay. Small
    objects are never met; only the largest candidates reach that far out."""

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        az, el = self._rng.uniform(-1, 1, 2)
        t = self._rng.uniform(0, 2 * math.pi)
        return np.array([az, el, math.cos(t), math.sin(t)], dtype=np.float32)


class RandomPokes:
    """Uniformly random poke actions (the agent-free baseline)."""

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        return self._rng.uniform(-1, 1, size=4).astype(np.float32)


class RandomSides:
    """Pokes through the centre from distinct sides of a fixed ``n_sides`` Fibonacci lattice, each
    picked uniformly among those not yet poked: the masked side-choice action space
    (``fistd.agents.sides``, ``train_ppo.py --sides N --maskable``) with a random policy, the
    baseline a trained side-choice agent has to beat. Once every side is used, all are free again."""

    def __init__(self, n_sides: int = 32, seed: int | None = None) -> None:
        self._actions = side_actions(n_sides)
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        self._free = list(range(len(self._actions)))

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        if not self._free:
            self.reset()
        return self._actions[self._free.pop(int(self._rng.integers(len(self._free))))]


class Strokes:
    """Continuous strokes (Fig. 1(c)) for ``action_mode="move"``: the probe is pushed towards the
    workspace centre while it slides along a tangent that turns every ``turn_every`` steps, so
    move-and-slide traces curves of contacts over the surface as a finger would."""

    action_mode = "move"

    def __init__(self, turn_every: int = 12, push: float = 0.6, seed: int | None = None) -> None:
        if turn_every < 1 or not 0.0 < push < 1.0:
            raise ValueError("turn_every must be >= 1 and push in (0, 1)")
        self.turn_every = turn_every
        self.push = push
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        self._t = 0
        self._tangent = self._rng.normal(size=3)

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        p = np.asarray(obs["probe"], np.float64)
        r = np.linalg.norm(p)
        inward = -p / r if r > 1e-9 else np.array([0.0, 0.0, -1.0])
        if self._t % self.turn_every == 0:
            self._tangent = self._rng.normal(size=3)
        self._t += 1
        tan = self._tangent - self._tangent.dot(inward) * inward
        tan /= max(np.linalg.norm(tan), 1e-9)
        slide = math.sqrt(1.0 - self.push**2)
        return (self.push * inward + slide * tan).astype(np.float32)


class OneSide:
    """Pokes from one half-space only — the side a person reaches from — aimed near the centre
    with a small normal spread (``aim_sigma``, in workspace units)."""

    def __init__(
        self, aim_sigma: float = 0.1, side: np.ndarray | None = None, seed: int | None = None
    ) -> None:
        self.aim_sigma = aim_sigma
        self._rng = np.random.default_rng(seed)
        self._fixed = None if side is None else np.asarray(side, np.float64) / np.linalg.norm(side)
        self.reset()

    def reset(self) -> None:
        s = self._fixed if self._fixed is not None else self._rng.normal(size=3)
        self._side = s / np.linalg.norm(s)

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        u = self._rng.normal(size=3)
        u /= np.linalg.norm(u)
        if u @ self._side < 0:
            u = -u
        return _aimed(u, self._rng, self.aim_sigma)


class Clustered:
    """A few regions of interest touched repeatedly (Fig. 1(b)): each episode draws ``clusters``
    directions (2–4 by default) and pokes from sides scattered around them."""

    def __init__(
        self,
        clusters: int | None = None,
        spread: float = 0.35,
        aim_sigma: float = 0.1,
        seed: int | None = None,
    ) -> None:
        self.clusters = clusters
        self.spread = spread
        self.aim_sigma = aim_sigma
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        n = self.clusters if self.clusters is not None else int(self._rng.integers(2, 5))
        c = self._rng.normal(size=(n, 3))
        self._centres = c / np.linalg.norm(c, axis=1, keepdims=True)

    def __call__(self, obs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        c = self._centres[self._rng.integers(len(self._centres))]
        u = c + self.spread * _unit(self._rng.normal(size=3))
        return _aimed(u / np.linalg.norm(u), self._rng, self.aim_sigma)


class Press:
    """Human-like sampling by pressing regions of interest (Section IV-A, Fig. 5(b): the operator
    collects "tactile signatures ... by pressing the regions of interest"): a person reaches one
    region with a poke, keeps the probe on the surface and rubs around it, then moves on.

    Each of ``regions`` regions (drawn per episode, directions on the sphere) gets one poke from a
    side scattered ``spread`` around it, then ``rubs`` moves (``action_mode="move"``) that push
    into the surface at the probe (``push``, the inward share of each move, against the normal of
    the contact nearest the probe) while sliding along a tangent redrawn every ``turn_every``
    moves; a probe that slid off an edge heads back to the contact nearest it. The pattern mixes
    pokes and moves, so it is stepped with :func:`step_policy` (or
    ``env.unwrapped.step_as(*policy.act(obs))``), not ``env.step``. With ``regions=None`` the
    budget sets it: ``ceil(touches / (1 + rubs))``; after the last region the first comes again.
    """

    action_mode = "mixed"

    def __init__(
        self,
        touches: int = 64,
        regions: int | None = None,
        rubs: int = 10,
        spread: float = 0.25,
        push: float = 0.5,
        turn_every: int = 4,
        aim_sigma: float = 0.1,
        seed: int | None = None,
    ) -> None:
        if rubs < 0 or turn_every < 1 or not 0.0 < push < 1.0 or (regions is not None and regions < 1):
            raise ValueError(
                f"need rubs >= 0, turn_every >= 1, push in (0, 1) and regions >= 1 or None; got "
                f"rubs={rubs}, turn_every={turn_every}, push={push}, regions={regions}"
            )
        self.regions = regions if regions is not None else max(1, math.ceil(touches / (1 + rubs)))
        self.rubs, self.spread, self.push = rubs, spread, push
        self.turn_every, self.aim_sigma = turn_every, aim_sigma
        self._rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        c = self._rng.normal(size=(self.regions, 3))
        self._centres = c / np.linalg.norm(c, axis=1, keepdims=True)
        self._step = 0
        self._tangent = self._rng.normal(size=3)
        self._touch_gap: float | None = None

    def act(self, obs: dict[str, np.ndarray]) -> tuple[str, np.ndarray]:
        """The next ``(mode, action)``: ``("poke", 4 numbers)`` or ``("move", 3 numbers)``."""
        region, k = divmod(self._step, 1 + self.rubs)
        self._step += 1
        if k == 0:
            self._touch_gap = None
            u = self._centres[region % self.regions] + self.spread * self._rng.normal(size=3)
            return "poke", _aimed(u / np.linalg.norm(u), self._rng, self.aim_sigma)
        probe = np.asarray(obs["probe"], np.float64)
        nearest = self._nearest_contact(obs, probe)
        if nearest is None:  # the poke missed: head for the centre
            r = np.linalg.norm(probe)
            return "move", (-probe / r if r > 1e-9 else np.array([0.0, 0.0, -1.0])).astype(np.float32)
        point, normal = nearest
        gap = float(np.linalg.norm(point - probe))
        if self._touch_gap is None:  # just after the poke the probe rests on its contact
            self._touch_gap = gap
        if gap > 1.5 * self._touch_gap:  # slid off an edge: back to where it last touched
            return "move", ((point - probe) / gap).astype(np.float32)
        inward = -normal / max(np.linalg.norm(normal), 1e-9)
        if (k - 1) % self.turn_every == 0:
            self._tangent = self._rng.normal(size=3)
        tan = self._tangent - self._tangent.dot(inward) * inward
        tan /= max(np.linalg.norm(tan), 1e-9)
        move = self.push * inward + math.sqrt(1.0 - self.push**2) * tan
        return "move", move.astype(np.float32)

    @staticmethod
    def _nearest_contact(
        obs: dict[str, np.ndarray], probe: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The observed contact nearest the probe and its normal (the buffer is not in arrival
        order once full, so the last row is not the last contact), or None before any contact."""
        filled = np.asarray(obs["mask"]) > 0.5
        if not filled.any():
            return None
        pts = np.asarray(obs["points"], np.float64)[filled]
        i = int(np.argmin(((pts - probe) ** 2).sum(1)))
        return pts[i], np.asarray(obs["normals"], np.float64)[filled][i]

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        raise TypeError(
            "Press mixes pokes and moves: step it with fistd.policies.step_policy(env, policy, obs) "
            "or env.unwrapped.step_as(*policy.act(obs))"
        )


def step_policy(env, policy, obs: dict[str, np.ndarray]):
    """One step of a scripted ``policy`` in ``env``: ``env.step(policy(obs))``, or for a policy
    that mixes pokes and moves (``action_mode == "mixed"``, :class:`Press`) the env's ``step_as``
    with the mode it asks for. Returns what ``step`` returns."""
    if getattr(policy, "action_mode", None) == "mixed":
        return env.unwrapped.step_as(*policy.act(obs))
    return env.step(policy(obs))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _aimed(u: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """A poke from side ``u`` whose line passes a normally spread offset across it."""
    e1 = np.cross([0.0, 0.0, 1.0], u)
    e1 = e1 / np.linalg.norm(e1) if np.linalg.norm(e1) > 1e-9 else np.array([1.0, 0.0, 0.0])
    e2 = np.cross(u, e1)
    off = sigma * (rng.normal() * e1 + rng.normal() * e2)
    scale = np.linalg.norm(off)
    if scale > AIM_SHARE:
        off *= AIM_SHARE / scale
    return poke_through(u, off)


#: Every scripted policy by name: ``make_policy(name, touches, seed)``.
POLICIES = (
    "spread",
    "random",
    "random-sides",
    "max-variance",
    "strokes",
    "one-side",
    "clustered",
    "rim",
    "press",
    "disambiguate",
    "lookahead",
    "lookahead-sides",
)


def make_policy(name: str, touches: int, seed: int | None = None):
    """A scripted policy by its name in :data:`POLICIES` (``strokes`` needs ``action_mode="move"``,
    ``press`` :func:`step_policy`, ``max-variance`` the variance observation, ``disambiguate``,
    ``lookahead`` and ``lookahead-sides`` a ``bind(env)`` before acting, and ``lookahead-sides``,
    which answers with a side index, ``fistd.agents.sides.SideChoice`` around the env)."""
    if name == "spread":
        return SpreadPokes(touches, seed=seed)
    if name == "random":
        return RandomPokes(seed=seed)
    if name == "random-sides":
        return RandomSides(seed=seed)
    if name == "max-variance":
        return MaxVariance(seed=seed)
    if name == "strokes":
        return Strokes(seed=seed)
    if name == "one-side":
        return OneSide(seed=seed)
    if name == "clustered":
        return Clustered(seed=seed)
    if name == "rim":
        return RimPokes(seed=seed)
    if name == "press":
        return Press(touches, seed=seed)
    if name == "disambiguate":
        from fistd.disambiguate import Disambiguate

        return Disambiguate(touches, seed=seed)
    if name == "lookahead":
        from fistd.lookahead import Lookahead

        return Lookahead(touches, seed=seed)
    if name == "lookahead-sides":
        from fistd.lookahead import SideLookahead

        return SideLookahead(touches, seed=seed)
    raise ValueError(f"unknown policy {name!r}; valid: {', '.join(POLICIES)}")


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
