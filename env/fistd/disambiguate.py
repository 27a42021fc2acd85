"""``Disambiguate``: pokes where the support set's registered candidates disagree most.

After a few spread pokes, every touch is chosen by what the cloud so far says the object could be:
the classifier's top candidates, each registered to the cloud (Section III-A), weighted by the
posterior of :meth:`fistd.Recognizer.hypotheses`. For each candidate poke line the probe's travel
until it would touch each hypothesised object is predicted with the env's own probe cast
(``fistd._core.ProbePredictor``), and the line whose predictions vary most under the weights is
poked — the touch whose outcome best tells the hypotheses apart (hypothesis-disambiguating touch
selection: Hsiao, Kaelbling and Lozano-Pérez, RSS 2010; Javdani et al., ICRA 2013). When the
weights have settled on one candidate, no line separates anything and the spread schedule goes on.
The weights also count what every earlier poke sensed, contact or free space (:class:`PokeRecord`):
a hypothesis that predicts a touch where the probe passed, or the reverse, loses weight.

It uses only what the agent observes (the contacts and normals, in metres once multiplied by the
workspace radius) and the support set's CAD models, never the true object or pose.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fistd.policies import _quat_matrix, fibonacci_directions, poke_action, spread_sides


@functools.lru_cache(maxsize=4)
def _support(weights: str, probe_radius: float, registration_params: tuple = ()):
    """One prepared Recognizer and ProbePredictor per weights file, probe and registration
    settings (``(name, value)`` pairs for ``fistd._core.RegistrationTargets``, sorted), shared by
    policies."""
    from fistd import _core
    from fistd import objects as library
    from fistd.recognition import Recognizer

    rec = Recognizer(weights, **dict(registration_params))
    rec.prepare()
    predictor = _core.ProbePredictor([library.load(i) for i in rec.classes], probe_radius)
    return rec, predictor


def poke_lines(actions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The probe paths of poke actions ``(M, 4)`` in a workspace of ``radius`` around the origin:
    ``(starts (M, 3), unit directions (M, 3), lengths (M,))``, computed by the env's own poke
    (``src/env/action.rs``)."""
    from fistd import _core

    return _core.poke_lines(np.atleast_2d(np.asarray(actions, np.float64)), float(radius))


def observed_cloud(obs: dict[str, np.ndarray], radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The contacts and normals of an observation, in metres (the observation divides points by
    the workspace radius)."""
    m = obs["mask"] > 0.5
    return obs["points"][m].astype(np.float64) * radius, obs["normals"][m].astype(np.float64)


def recognisable(points: np.ndarray) -> bool:
    """Whether :meth:`fistd.Recognizer.hypotheses` accepts the cloud: at least 3 distinct points
    spread over more than 1 mm (a few contacts of one tight spot are not)."""
    if len(np.unique(np.round(points, 6), axis=0)) < 3:
        return False
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) >= 1e-3


#: Standard deviation (m) of a poke's observed travel about a hypothesis' prediction: registration
#: poses are a few mm off on sparse clouds.
TRAVEL_SIGMA = 0.005
#: A poke disagreeing with a hypothesis by more than this (m) counts as this much: a wrong pose of
#: the right model must not be ruled out by one poke.
TRAVEL_CAP = 0.015


def line_of_action(action: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The probe's path ``(start, unit direction, length)`` of one poke action (see
    :func:`poke_lines`)."""
    starts, dirs, lengths = poke_lines(action, radius)
    return starts[0], dirs[0], float(lengths[0])


class PokeRecord:
    """An episode's pokes and what each sensed: the line and how far the probe travelled along it
    (the whole line on a miss). The evidence of a poke is its outcome, contact *and* free space."""

    def __init__(self) -> None:
        self.starts: list[np.ndarray] = []
        self.directions: list[np.ndarray] = []
        self.lengths: list[float] = []
        self.travels: list[float] = []

    def add(self, line: tuple[np.ndarray, np.ndarray, float], probe_after: np.ndarray) -> None:
        """Records a poke along ``line`` after which the probe centre was at ``probe_after`` (m)."""
        start, d, length = line
        self.starts.append(start)
        self.directions.append(d)
        self.lengths.append(length)
        self.travels.append(float(np.clip((np.asarray(probe_after, np.float64) - start) @ d, 0.0, length)))

    def log_likelihood(self, predictor, hyp) -> np.ndarray:
        """``(K,)``: log-likelihood of the recorded outcomes under each hypothesis of ``hyp`` (a
        :class:`fistd.recognition.Hypotheses`), a capped Gaussian on observed minus predicted
        travel (:data:`TRAVEL_SIGMA`, :data:`TRAVEL_CAP`)."""
        if not self.travels:
            return np.zeros(len(hyp.indices))
        lengths = np.array(self.lengths)
        pred = predictor.travel(
            hyp.indices, hyp.transforms, np.array(self.starts), np.array(self.directions), lengths
        )
        r = np.minimum(
            np.abs(np.minimum(pred, lengths[None, :]) - np.array(self.travels)[None, :]), TRAVEL_CAP
        )
        return -(r**2).sum(axis=1) / (2 * TRAVEL_SIGMA**2)


def weigh_outcomes(hyp, record: PokeRecord, predictor):
    """``hyp`` with its weights multiplied by the likelihood of the recorded poke outcomes."""
    logw = np.log(np.maximum(hyp.weights, 1e-300)) + record.log_likelihood(predictor, hyp)
    w = np.exp(logw - logw.max())
    hyp.weights = w / w.sum()
    return hyp


class Disambiguate:
    """Spread pokes first, then the poke that best separates the registered candidates.

    ``spread_first`` pokes follow the schedule :class:`fistd.policies.SpreadPokes` would use for
    ``touches`` pokes; every later poke is the best of ``candidates`` lines from evenly spread sides
    (through the centre; with ``aim_sigma`` > 0 half of them get aim offsets of that standard
    deviation, which miss more often and did worse on calibration seeds) scored by the weighted
    variance of the predicted probe travel over the ``top_k`` hypotheses (a miss counts as the
    whole line); below ``min_spread`` (m, standard deviation) no line separates them and the
    schedule's next side is poked. With ``poses`` > 1 each candidate brings up to that many of its
    registration's poses (:meth:`fistd.Recognizer.hypotheses`); ``registration`` is how they are
    registered (``fistd.recognition.recognizer.REGISTRATIONS``) and ``registration_params`` sets
    the registration's search (``fistd._core.RegistrationTargets`` keywords, e.g.
    ``{"translations": 6}``; by default its own). The policy reads the workspace and
    probe radii from the env: call :meth:`bind` with it once (the evaluation harness does).
    """

    def __init__(
        self,
        touches: int = 16,
        seed: int | None = None,
        spread_first: int = 8,
        candidates: int = 96,
        top_k: int = 5,
        aim_sigma: float = 0.0,
        min_spread: float = 0.001,
        weights: str | Path | None = None,
        poses: int = 1,
        registration: str = "points",
        registration_params: Mapping[str, object] | None = None,
    ) -> None:
        from fistd.recognition import DEFAULT_WEIGHTS
        from fistd.recognition.recognizer import REGISTRATIONS, registration_params_key

        if touches < 1 or spread_first < 0 or candidates < 1 or not 1 <= top_k <= 24:
            raise ValueError(
                "touches and candidates must be >= 1, spread_first >= 0 and top_k in 1..24, got "
                f"{touches}, {candidates}, {spread_first} and {top_k}"
            )
        if not (aim_sigma >= 0 and min_spread >= 0):
            raise ValueError(f"aim_sigma and min_spread must be >= 0, got {aim_sigma} and {min_spread}")
        if isinstance(poses, bool) or not isinstance(poses, int | np.integer) or not 1 <= poses <= 3:
            raise ValueError(f"poses must be an integer in 1..3 (poses per candidate), got {poses!r}")
        if registration not in REGISTRATIONS:
            raise ValueError(f"registration must be one of {', '.join(REGISTRATIONS)}, got {registration!r}")
        self.poses, self.registration = int(poses), registration
        self.registration_params = registration_params_key(registration_params)
        self.touches, self.spread_first, self.candidates, self.top_k = (
            touches,
            spread_first,
            candidates,
            top_k,
        )
        self.aim_sigma, self.min_spread = aim_sigma, min_spread
        self.weights = str(weights or DEFAULT_WEIGHTS)
        self.workspace_radius: float | None = None
        self.probe_radius: float | None = None
        self._rng = np.random.default_rng(seed)
        #: Per poke of the episode: "spread", "chosen" or "settled" (the schedule, once settled).
        self.log: list[str] = []
        self.reset()

    def bind(self, env) -> Disambiguate:
        """Reads the workspace and probe radii of ``env`` (a ``fistd/TactileExplore-v0``; pokes,
        no table)."""
        u = env.unwrapped
        if getattr(u, "action_mode", "poke") != "poke":
            raise ValueError("Disambiguate needs action_mode='poke'")
        if getattr(u, "_init_kwargs", {}).get("table"):
            raise ValueError("Disambiguate predicts free-space pokes; it does not support table=True")
        self.workspace_radius = float(u.workspace_radius)
        self.probe_radius = float(u.probe_radius)
        return self

    def support(self):
        """``(Recognizer, ProbePredictor)`` shared by every policy with this one's classifier
        weights, probe and registration settings (``registration_params``)."""
        return _support(self.weights, self.probe_radius, self.registration_params)

    def reset(self) -> None:
        self._sides = spread_sides(self.touches, self._rng)
        self._next = 0
        self.log = []
        self.record = PokeRecord()
        self._last: np.ndarray | None = None

    def _scheduled(self, why: str) -> np.ndarray:
        side = self._sides[self._next % len(self._sides)]
        self._next += 1
        self.log.append(why)
        return self._act(poke_action(side))

    def _act(self, a: np.ndarray) -> np.ndarray:
        self._last = a
        return a

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        belief = self._belief(obs)
        if belief is None:
            return self._scheduled("spread")
        hyp, pts, normals = belief
        actions = self._candidate_actions()
        score = self._scores(hyp, actions, pts, normals)
        j = int(np.argmax(score))
        if self._settled(score[j]):
            return self._scheduled("settled")
        self.log.append("chosen")
        return self._act(actions[j])

    def _belief(self, obs: dict[str, np.ndarray]):
        """Records what the previous poke sensed; then, once past the spread pokes and with a
        recognisable cloud, ``(hypotheses weighted by the cloud and the poke outcomes, points,
        normals)``; else None (the schedule's next side is poked)."""
        if self.workspace_radius is None:
            name = type(self).__name__
            raise RuntimeError(f"call {name}.bind(env) before acting (it needs the workspace radius)")
        if self._last is not None:  # what the previous poke sensed
            self.record.add(
                line_of_action(self._last, self.workspace_radius), obs["probe"] * self.workspace_radius
            )
        if len(self.log) < self.spread_first:
            return None
        pts, normals = observed_cloud(obs, self.workspace_radius)
        if not recognisable(pts):
            return None
        rec, predictor = self.support()
        hyp = rec.hypotheses(pts, normals, top_k=self.top_k, poses=self.poses, registration=self.registration)
        hyp = weigh_outcomes(hyp, self.record, predictor)
        return hyp, pts, normals

    def _settled(self, best: float) -> bool:
        """Whether even the best candidate's score separates nothing: its predictions spread by
        less than ``min_spread``."""
        return best < self.min_spread**2

    def _scores(self, hyp, actions: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(M,)``: the weighted variance of the predicted probe travel of each candidate."""
        _, predictor = self.support()
        starts, dirs, lengths = poke_lines(actions, self.workspace_radius)
        travel = predictor.travel(hyp.indices, hyp.transforms, starts, dirs, lengths)
        travel = np.minimum(travel, lengths[None, :])  # a miss senses the whole line as free
        w = hyp.weights
        mean = w @ travel
        return w @ (travel - mean) ** 2

    def _candidate_actions(self) -> np.ndarray:
        """``(candidates, 4)`` poke actions from evenly spread sides under a fresh rotation."""
        q = self._rng.normal(size=4)
        sides = fibonacci_directions(self.candidates) @ _quat_matrix(q / np.linalg.norm(q)).T
        aims = np.zeros((self.candidates, 2))
        half = self.candidates // 2
        aims[half:] = self._rng.normal(scale=self.aim_sigma, size=(self.candidates - half, 2))
        return np.stack([poke_action(u, (a[0], a[1])) for u, a in zip(sides, aims, strict=True)])
