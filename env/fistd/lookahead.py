"""``Lookahead``: pokes where the classifier is expected to name the object most surely next.

:class:`fistd.disambiguate.Disambiguate` pokes where the registered candidates' predicted probe
travel disagrees most: it separates the hypotheses, but the env's verdict (``info["correct"]``)
is the classifier's, and a touch that separates two poses of one model, or two models the
classifier already tells apart, does nothing for it. ``Lookahead`` scores each candidate poke by
the verdict itself, one touch ahead: for every registered hypothesis it predicts the contact the
env's sensor would record (``fistd._core.ProbePredictor.contacts``: the env's probe cast, closest
point and smooth normal on the hypothesised model), adds it to the cloud, classifies, and takes the
classifier's probability of that hypothesis' class; the score is its expectation under the
hypotheses' posterior weights (a miss adds no contact, so it scores the cloud as it is). It is
one-step expected-utility touch selection (the classifier's probability of the truth as the
utility; cf. Hsiao, Kaelbling and Lozano-Pérez, RSS 2010, for the planning view, and Denzler and
Brown, PAMI 2002, for active recognition).

It reads only the observation (contacts, normals, the probe) and the support set, never the true
object or pose. The classifier it looks ahead with is the env's network, as the env runs it
(``fistd._core.IncrementalClassifier``: the cloud's triplets, then the new contact's), with its own
triplet draws (``classifier_seeds`` of them, averaged; every candidate is scored on the same
draws), not the env's.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fistd.disambiguate import Disambiguate, poke_lines

#: What a hypothesis earns for a candidate poke, weighted by its posterior weight: ``probability``,
#: the classifier's probability of its class once its predicted contact is added (the default);
#: ``top1``, whether the classifier then names its class (the env's verdict, ``info["correct"]``),
#: plus that probability, which breaks the many ties of a 0/1 score.
UTILITIES = ("probability", "top1")


class Lookahead(Disambiguate):
    """Spread pokes first, then the poke after which the classifier's expected probability of the
    true object is highest.

    ``spread_first`` pokes follow the schedule :class:`fistd.policies.SpreadPokes` would use for
    ``touches`` pokes; every later poke is the best of ``candidates`` lines through the centre from
    evenly spread sides (a fresh rotation each poke), scored over the ``top_k`` registered
    hypotheses whose weight is at least ``min_weight`` (the rest add the same to every candidate).
    ``utility`` is what each hypothesis scores (:data:`UTILITIES`); with ``poses`` > 1 each
    registered candidate brings up to that many poses (``Recognizer.hypotheses``). Call
    :meth:`bind` with the env once (the evaluation harness does).
    """

    def __init__(
        self,
        touches: int = 16,
        seed: int | None = None,
        spread_first: int = 8,
        candidates: int = 192,
        top_k: int = 5,
        classifier_seeds: int = 2,
        min_weight: float = 1e-4,
        weights: str | Path | None = None,
        utility: str = "probability",
        poses: int = 1,
        registration: str = "points",
        registration_params: Mapping[str, object] | None = None,
    ) -> None:
        if classifier_seeds < 1 or not 0 <= min_weight < 1:
            raise ValueError(
                "classifier_seeds must be >= 1 and min_weight in [0, 1), got "
                f"{classifier_seeds} and {min_weight}"
            )
        if utility not in UTILITIES:
            raise ValueError(f"utility must be one of {', '.join(UTILITIES)}, got {utility!r}")
        super().__init__(
            touches,
            seed,
            spread_first=spread_first,
            candidates=candidates,
            top_k=top_k,
            weights=weights,
            poses=poses,
            registration=registration,
            registration_params=registration_params,
        )
        self.classifier_seeds, self.min_weight = int(classifier_seeds), float(min_weight)
        self.utility = utility

    def _settled(self, best: float) -> bool:
        """Never: a poke that cannot raise the expected probability is as good as the schedule's,
        so every poke after the spread ones is chosen."""
        return False

    def _scores(self, hyp, actions: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(M,)``: the expected :attr:`utility` after each candidate poke (by default the expected
        classifier probability of the truth)."""
        from fistd import _core

        rec, predictor = self.support()
        keep = [k for k, w in enumerate(hyp.weights) if w >= self.min_weight]  # the rest add a constant
        classes = [hyp.indices[k] for k in keep]
        starts, dirs, lengths = poke_lines(actions, self.workspace_radius)
        _, points, contact_normals = predictor.contacts(classes, hyp.transforms[keep], starts, dirs, lengths)
        hit = ~np.isnan(points[..., 0])  # (K, M); a miss leaves the cloud as it is
        score = np.zeros(len(actions))
        probs = np.zeros((len(keep), len(actions), len(rec.classes)))  # "top1": the draws' mean
        for s in range(self.classifier_seeds):
            state = _core.IncrementalClassifier(rec.net, s)
            state.add(pts, normals)
            now = np.asarray(state.probabilities(), np.float64)
            for i, (cls, k) in enumerate(zip(classes, keep, strict=True)):
                p = np.tile(now, (len(actions), 1))
                h = hit[i]
                if h.any():
                    p[h] = state.probabilities_if_added(points[i, h], contact_normals[i, h])
                score += hyp.weights[k] * p[:, cls] / self.classifier_seeds
                if self.utility == "top1":
                    probs[i] += p / self.classifier_seeds
        if self.utility == "top1":  # the verdict of the draws' mean, on top of its probability
            for i, (cls, k) in enumerate(zip(classes, keep, strict=True)):
                score += hyp.weights[k] * (probs[i].argmax(axis=1) == cls)
        return score


class SideLookahead(Lookahead):
    """:class:`Lookahead` in the side-choice action space (``fistd.agents.sides``): each poke is one
    of the ``n_sides`` sides of the fixed lattice, its action the side's index, not yet poked.

    The first ``spread_first`` pokes spread over the lattice (each the side farthest from those
    poked, the first side first); every later one is the unused side of highest expected
    classifier probability of the truth (:class:`Lookahead`'s score). It is the teacher
    ``agents/imitate_lookahead.py`` distils into a side-scoring network: :meth:`side_scores` gives
    every side's score at an observation, and :meth:`took` records the side actually poked, so the
    teacher can label states another policy reached (DAgger). Use it through :meth:`wrap` of the
    env, after :meth:`bind` with it.
    """

    def __init__(self, touches: int = 16, n_sides: int = 32, seed: int | None = None, **settings) -> None:
        """``settings``: :class:`Lookahead`'s (``spread_first``, ``top_k``, ``classifier_seeds``,
        ``min_weight``, ``weights``, ``utility``, ``poses``); its candidates are the lattice's
        sides."""
        from fistd.policies import fibonacci_directions, side_actions

        self.table = side_actions(n_sides)  # validates n_sides
        self.n_sides = int(n_sides)
        self.dirs = fibonacci_directions(self.n_sides)
        super().__init__(touches, seed, candidates=self.n_sides, **settings)

    def wrap(self, env):
        """``env`` with side actions (``fistd.agents.sides.SideChoice``), what this policy acts in."""
        from fistd.agents.sides import SideChoice

        return SideChoice(env, self.n_sides)

    def reset(self) -> None:
        super().reset()
        self.used = np.zeros(self.n_sides, bool)
        #: What the last :meth:`observe` returned: ``(hypotheses, points (m), normals)`` at a
        #: "chosen" state, None at a "spread" one.
        self.belief = None

    def observe(self, obs: dict[str, np.ndarray]):
        """Records the last poke's outcome from ``obs``, the observation after the pokes
        :meth:`took` recorded, and returns (and keeps as :attr:`belief`) what the next poke is
        chosen from: ``(hypotheses, points (m), normals)``, or None while the spread pokes last
        (or the cloud is not recognisable). Call once per observation."""
        self.belief = self._belief(obs)
        if self.used.all():
            self.used[:] = False  # a budget above n_sides: the lattice starts over
        return self.belief

    def spread_scores(self) -> np.ndarray:
        """``(n_sides,)``: minus each side's largest cosine to a side already poked (all 0 before
        the first poke); used sides ``-inf``. Its argmax is the spread pokes' next side."""
        cos = self.dirs @ self.dirs[self.used].T
        score = -cos.max(axis=1) if self.used.any() else np.zeros(self.n_sides)
        score[self.used] = -np.inf
        return score

    def side_scores(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, str]:
        """``(scores (n_sides,), kind)`` at ``obs`` (see :meth:`observe`); used sides score
        ``-inf``. ``kind`` is "spread" (:meth:`spread_scores`) or "chosen" (the expected
        probability of the truth). Call once per observation: it records the last poke's
        outcome."""
        belief = self.observe(obs)
        if belief is None:
            return self.spread_scores(), "spread"
        hyp, pts, normals = belief
        score = np.full(self.n_sides, -np.inf)
        free = np.flatnonzero(~self.used)
        score[free] = self._scores(hyp, self.table[free], pts, normals)
        return score, "chosen"

    def took(self, side: int, kind: str) -> None:
        """Records that side ``side`` was poked (its outcome is read from the next observation);
        ``kind`` is what :meth:`side_scores` said of the state it was poked from."""
        if not (isinstance(side, (int, np.integer)) and 0 <= side < self.n_sides):
            raise ValueError(f"side must be an integer in 0..{self.n_sides - 1}, got {side!r}")
        if kind not in ("spread", "chosen"):
            raise ValueError(f"kind must be 'spread' or 'chosen', got {kind!r}")
        self.used[int(side)] = True
        self.log.append(kind)
        self._act(self.table[int(side)])

    def __call__(self, obs: dict[str, np.ndarray]) -> int:
        score, kind = self.side_scores(obs)
        side = int(np.argmax(score))
        self.took(side, kind)
        return side
