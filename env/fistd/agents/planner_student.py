"""A network fitted to the lookahead planner's choices, acting as the planner does.

``fistd.lookahead.Lookahead`` (``lookahead``) chooses each poke after its spread ones by running
the classifier on the contact every registered hypothesis predicts on each of 192 fresh candidate
lines. A student here sees the same candidates and the same registered hypotheses, with the
contact each predicts (``fistd._core.ProbePredictor.contacts``), but never the classifier's
answer: a small MLP (:func:`mlp`) gives every candidate a logit from that candidate's features,
and the student pokes the highest. ``agents/probe_lookahead.py`` collects the planner's states
(:class:`LineTeacher`), fits the network to its scores (and DAgger on the student's own states),
and ships it with :func:`save_student`; ``--policy trained:<name>`` loads it (:func:`load_student`).

The feature sets, per candidate side (:func:`features`):

- ``observation``: the side scorer's own features (``fistd.agents.side_scorer.side_features``:
  direction, used, nearest used, the contacts near the side's line and facing it);
- ``hypotheses``: those, plus for the 3 heaviest hypotheses the weight, the classifier's
  probability, whether its class is the heaviest's, and the predicted contact: hit, travel, its
  distance to the nearest contact sensed so far, its point and normal (world frame), the normal's
  alignment with the side; and the weighted variance of the predicted travel (``disambiguate``'s
  score);
- ``model-frame``: the side scorer's features, plus the heaviest hypothesis' class (one-hot) and
  its predicted contact point, normal and the side's direction in that model's frame (where a
  location means the same part of the object in every episode), hit, distance to the sensed
  contacts, weight and classifier probability;
- ``all``: both of the last two;
- ``answer``, a diagnostic and not a student: the side scorer's features, plus the classifier's
  probability of the heaviest hypothesis' class once its predicted contact on the side is added
  (one triplet draw; a predicted miss keeps the cloud), less the probability now. That is the
  planner's score with one hypothesis and one draw.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fistd.lookahead import Lookahead
from fistd.recognition.recognizer import SUPPORT_SET

#: Hypotheses kept per state (the planner's ``top_k``), heaviest first; fewer are zero-padded.
K = 5
FEATURE_SETS = ("observation", "hypotheses", "model-frame", "all", "answer")


def _pad(a: np.ndarray, fill: float = 0.0) -> np.ndarray:
    if len(a) >= K:
        return a[:K]
    return np.concatenate([a, np.full((K - len(a),) + a.shape[1:], fill)])


def state_record(hyp, obs: dict, lines, support, used: np.ndarray, radius: float) -> dict:
    """One chosen state as the saved data holds it (without the teacher's scores): the sides
    used, the observation, the top hypotheses ``hyp`` (a belief's), heaviest first, and the
    contact each predicts on every side's line (``lines``, :func:`fistd.disambiguate.poke_lines`),
    in a workspace of ``radius`` (m)."""
    starts, dirs, lengths = lines
    rec, predictor = support
    order = np.argsort(-np.asarray(hyp.weights))
    cls = [hyp.indices[i] for i in order]
    tf = np.asarray(hyp.transforms)[order]
    travel, points, normals = predictor.contacts(cls, tf, starts, dirs, lengths)
    return {
        "used": np.asarray(used, np.float64),
        "obs_points": obs["points"],
        "obs_normals": obs["normals"],
        "obs_mask": obs["mask"],
        "weights": _pad(np.asarray(hyp.weights)[order]),
        "classes": _pad(np.asarray(cls, np.float64), -1.0),
        "classifier": _pad(np.asarray(hyp.classifier)[order]),
        "transforms": _pad(tf),
        "hit": _pad((~np.isnan(points[..., 0])).astype(np.float64)),
        "travel": _pad(np.minimum(travel, lengths[None]) / lengths[None]),
        "points": _pad(np.nan_to_num(points) / radius),
        "normals": _pad(np.nan_to_num(normals)),
        "workspace_radius": radius,
    }


def _side_dirs(d: dict) -> np.ndarray:
    """``(S, n, 3)``: each state's candidate side directions: its own (``d["dirs"]``, the line
    teacher's candidates) or the lattice's."""
    from fistd.policies import fibonacci_directions

    s, n = d["used"].shape
    if "dirs" in d:
        return np.asarray(d["dirs"], np.float64)
    return np.broadcast_to(fibonacci_directions(n), (s, n, 3))


def _observation_features(d: dict) -> np.ndarray:
    """``(S, n, 9)``: the side scorer's per-side features of the saved observations, on the
    lattice (``d["used"]`` the sides poked) or, where the states carry their own candidates
    (``d["dirs"]``, unused), on those, after pokes from the directions ``d["poked"]`` (``(S, P,
    3)``, NaN-padded), which count as used sides after the candidates."""
    import torch

    from fistd.agents.side_scorer import side_features
    from fistd.policies import fibonacci_directions

    def run(d, used, dirs):
        t = {k: torch.as_tensor(d[k], dtype=torch.float32) for k in ("obs_points", "obs_normals", "obs_mask")}
        with torch.no_grad():
            return side_features(
                t["obs_points"],
                t["obs_normals"],
                t["obs_mask"],
                torch.as_tensor(used, dtype=torch.float32),
                torch.as_tensor(dirs, dtype=torch.float32),
            ).numpy()

    used = d["used"]
    if "dirs" not in d:
        return run(d, used, fibonacci_directions(used.shape[1]))
    out = []
    for i in range(len(used)):  # each state its own candidates and pokes
        poked = d["poked"][i][~np.isnan(d["poked"][i][:, 0])]
        dirs = np.concatenate([d["dirs"][i], poked])
        flags = np.concatenate([used[i], np.ones(len(poked))])[None]
        one = {k: d[k][i : i + 1] for k in ("obs_points", "obs_normals", "obs_mask")}
        out.append(run(one, flags, dirs)[0, : used.shape[1]])
    return np.stack(out)


def _novelty(d: dict, j: int) -> np.ndarray:
    """``(S, n)``: distance (workspace units) of hypothesis ``j``'s predicted contact on each side
    to the nearest contact sensed so far; 2 on a predicted miss or with no contact."""
    gap = np.linalg.norm(d["points"][:, j, :, None, :] - d["obs_points"][:, None, :, :], axis=-1)
    gap = np.where(d["obs_mask"][:, None, :] > 0.5, gap, np.inf).min(axis=-1)
    return np.where((d["hit"][:, j] > 0) & np.isfinite(gap), gap, 2.0)


def _classifier_answer(d: dict) -> np.ndarray:
    """``(S, n)``: the env's classifier's probability of the heaviest hypothesis' class after
    adding its predicted contact on each side (a miss adds none), less the probability now; one
    triplet draw (seed 0), incremental as the env and the planner classify."""
    from fistd import _core
    from fistd.recognition import DEFAULT_WEIGHTS

    net = _core.TriangleNet(str(DEFAULT_WEIGHTS))
    out = np.zeros(d["used"].shape)
    for i in range(len(out)):
        r, cls, hit = d["workspace_radius"][i], int(d["classes"][i, 0]), d["hit"][i, 0] > 0
        m = d["obs_mask"][i] > 0.5
        state = _core.IncrementalClassifier(net, 0)
        state.add(d["obs_points"][i][m].astype(np.float64) * r, d["obs_normals"][i][m].astype(np.float64))
        now = float(state.probabilities()[cls])
        if hit.any():
            pts = (d["points"][i, 0][hit] * r).astype(np.float64)  # saved as float32
            nrm = d["normals"][i, 0][hit].astype(np.float64)
            out[i, hit] = state.probabilities_if_added(pts, nrm)[:, cls] - now
    return out


def features(d: dict, which: str, stats: tuple | None = None) -> tuple[np.ndarray, tuple]:
    """``(S, n, F)`` per-side features of feature set ``which`` (module doc), standardised by
    ``stats`` (``(mean, std)`` per feature; by default the batch's own), and the stats used. The
    sides are the lattice's, or each state's own candidates (see :func:`_observation_features`)."""
    s, n = d["used"].shape
    parts = [_observation_features(d)]
    dirs = _side_dirs(d)
    per_state = lambda v: np.repeat(np.asarray(v, np.float64)[:, None, None], n, axis=1)  # noqa: E731
    if which in ("hypotheses", "all"):
        same = d["classes"] == d["classes"][:, :1]
        for j in range(3):
            parts += [
                per_state(d["weights"][:, j]),
                per_state(d["classifier"][:, j]),
                per_state(same[:, j]),
                d["hit"][:, j, :, None],
                d["travel"][:, j, :, None],
                _novelty(d, j)[..., None],
                np.einsum("skc,skc->sk", d["normals"][:, j], dirs)[..., None],
                d["points"][:, j],
                d["normals"][:, j],
            ]
        w = d["weights"][:, :, None]
        mean = (w * d["travel"]).sum(axis=1, keepdims=True)
        parts.append(((w * (d["travel"] - mean) ** 2).sum(axis=1))[..., None])
    if which in ("model-frame", "all"):
        a, t = d["transforms"][:, 0, :3, :3], d["transforms"][:, 0, :3, 3]
        rot = a / np.cbrt(np.abs(np.linalg.det(a)))[:, None, None]  # the similarity's rotation
        metres = d["points"][:, 0] * d["workspace_radius"][:, None, None]
        local = np.einsum("sab,skb->ska", a, metres) + t[:, None]
        hit = d["hit"][:, 0, :, None]
        onehot = np.zeros((s, 24))
        onehot[np.arange(s), d["classes"][:, 0].astype(int)] = 1.0
        parts += [
            np.repeat(onehot[:, None], n, axis=1),
            np.where(hit > 0, local * 10.0, 0.0),  # decimetres
            np.einsum("sab,skb->ska", rot, d["normals"][:, 0]),
            np.einsum("sab,skb->ska", rot, dirs),
            hit,
            _novelty(d, 0)[..., None],
            per_state(d["weights"][:, 0]),
            per_state(d["classifier"][:, 0]),
        ]
    if which == "answer":
        parts.append(_classifier_answer(d)[..., None])
    x = np.concatenate(parts, axis=-1)
    if stats is None:
        flat = x.reshape(-1, x.shape[-1])
        stats = (flat.mean(axis=0), flat.std(axis=0) + 1e-6)
    return ((x - stats[0]) / stats[1]).astype(np.float32), stats


def mlp(width: int, hidden: int):
    """The student: one logit per side from that side's ``width`` features, two hidden layers."""
    from torch import nn

    return nn.Sequential(
        nn.Linear(width, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1)
    )


def ensemble(nets: list):
    """Several students fitted to the same states from different seeds, as one network whose
    logit is the mean of theirs (one net is returned as it is). Averaging cancels the part of
    each fit's choice that comes from its initialisation and batch order, not from the data."""
    if len(nets) == 1:
        return nets[0]
    import torch
    from torch import nn

    class MeanLogit(nn.Module):
        def __init__(self, members) -> None:
            super().__init__()
            self.members = nn.ModuleList(members)

        def forward(self, x):
            return torch.stack([m(x) for m in self.members]).mean(dim=0)

    return MeanLogit(nets)


def members(net) -> list:
    """The MLPs in ``net``: an :func:`ensemble`'s members, or ``[net]``."""
    return list(getattr(net, "members", [net]))


def from_state_dict(state: dict):
    """The student network whose weights are ``state`` (an :func:`mlp`'s or an
    :func:`ensemble`'s ``state_dict()``), with those weights."""
    n = len({k.split(".")[1] for k in state if k.startswith("members.")})  # 0: a single MLP
    first = state["members.0.0.weight" if n else "0.weight"]
    net = ensemble([mlp(first.shape[1], first.shape[0]) for _ in range(n or 1)])
    net.load_state_dict(state)
    return net


class LineTeacher(Lookahead):
    """``lookahead`` itself (:class:`fistd.lookahead.Lookahead`: its spread pokes, then the best
    of 192 fresh lines per poke), keeping at each chosen state (:attr:`chosen`, else None) the
    record the saved data holds, with its candidates' side directions (``dirs``), the directions
    poked so far (``poked``, NaN-padded to the budget) and its candidates' ``scores``."""

    def reset(self) -> None:
        super().reset()
        self.poked: list[np.ndarray] = []
        self.chosen: dict | None = None

    def __call__(self, obs: dict) -> np.ndarray:
        self.obs, self.chosen = obs, None
        return super().__call__(obs)

    def _act(self, a: np.ndarray) -> np.ndarray:
        from fistd.disambiguate import poke_lines

        self.poked.append(-poke_lines(a, self.workspace_radius)[1][0])  # the side it comes from
        return super()._act(a)

    def state(self, hyp, actions: np.ndarray) -> dict:
        """The saved record of the state now, ``actions`` its candidates."""
        from fistd.disambiguate import poke_lines

        lines = poke_lines(actions, self.workspace_radius)
        support = self.support()
        row = state_record(hyp, self.obs, lines, support, np.zeros(len(actions)), self.workspace_radius)
        poked = np.full((self.touches, 3), np.nan)
        poked[: len(self.poked)] = self.poked
        return row | {"dirs": -lines[1], "poked": poked}

    def _scores(self, hyp, actions: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        score = super()._scores(hyp, actions, pts, normals)
        self.chosen = self.state(hyp, actions) | {"scores": score}
        return score


class LineStudent(LineTeacher):
    """A network fitted to :class:`LineTeacher`'s choices acting as it does — the same spread
    pokes, the same 192 fresh candidates per poke — but scoring the candidates by its logits on
    the feature set's features instead of by the classifier."""

    def __init__(
        self,
        net,
        which: str,
        stats: tuple,
        touches: int,
        seed: int | None = 0,
        label: bool = False,
        registration: str = "points",
        registration_params: dict | None = None,
    ) -> None:
        """``label``: also score each chosen state's candidates as ``lookahead`` does and keep
        them in :attr:`chosen` (DAgger's labels; the student still acts by its own scores).
        ``registration``: how the hypotheses its features read are registered
        (``fistd.recognition.recognizer.REGISTRATIONS``), as for the teacher it was fitted to, and
        ``registration_params`` that registration's search settings (``fistd.disambiguate``)."""
        super().__init__(touches, seed, registration=registration, registration_params=registration_params)
        self.net, self.which, self.stats, self.label = net.eval(), which, stats, label

    def _scores(self, hyp, actions: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        import torch

        row = self.state(hyp, actions)
        x, _ = features({k: np.asarray(v)[None] for k, v in row.items()}, self.which, self.stats)
        if self.label:
            self.chosen = row | {"scores": Lookahead._scores(self, hyp, actions, pts, normals)}
        with torch.no_grad():
            return self.net(torch.as_tensor(x)).squeeze(-1)[0].numpy().astype(np.float64)


def _check_classes(given: Sequence[str], classes: Sequence[str]) -> None:
    unknown = [c for c in given if c not in classes]
    if unknown:
        raise ValueError(f"spread_classes {unknown} are not support-set objects; valid: {list(classes)}")


class SideStudent:
    """A network fitted to ``lookahead-sides``' choices (:class:`fistd.lookahead.SideLookahead`,
    on the side lattice), acting as it does: its spread pokes over the lattice, then at every
    chosen state the unused side of highest logit from the feature set's features, computed
    online from the registered hypotheses as the saved states hold them (:func:`state_record`).
    It never scores a side by the classifier; only :meth:`SideLookahead.observe` (the belief) and
    :meth:`SideLookahead.spread_scores` of its teacher are used. It acts through :meth:`wrap`
    (side actions). ``registration`` is how the hypotheses are registered, as for its teacher
    (``fistd.recognition.recognizer.REGISTRATIONS``), and ``registration_params`` the
    registration's search settings (``fistd.disambiguate.Disambiguate``).

    ``spread_classes``: support-set objects the network is not trusted on. At a chosen state whose
    heaviest hypothesis is one of them the student pokes its teacher's spread side instead (the
    unused side farthest from those poked). The rule for which: the classes on whose held-out
    states the fit picks no better than a random unused side (``agents/probe_lookahead.py``'s
    ``val_recovered_per_object`` at most 0), where a network's pick carries no information and
    the spread side at least covers the object."""

    def __init__(
        self,
        net,
        which: str,
        stats: tuple,
        touches: int,
        n_sides: int = 32,
        registration: str = "points",
        registration_params: dict | None = None,
        spread_classes: Sequence[str] = (),
    ) -> None:
        from fistd.disambiguate import poke_lines
        from fistd.lookahead import SideLookahead

        self.net, self.which, self.stats = net.eval(), which, stats
        self.registration = registration
        #: Support-set ids at whose states (the heaviest hypothesis' class) the student defers
        #: to its teacher's spread rule (:meth:`SideLookahead.spread_scores`).
        one = isinstance(spread_classes, str)  # one id, not its characters
        self.spread_classes = (spread_classes,) if one else tuple(spread_classes)
        _check_classes(self.spread_classes, SUPPORT_SET)
        #: Chosen states this episode at which it deferred.
        self.deferred = 0
        self.teacher = SideLookahead(
            touches, n_sides=n_sides, registration=registration, registration_params=registration_params
        )
        self._poke_lines = poke_lines

    @property
    def touches(self) -> int:
        """The budget its spread schedule is laid out for (a :class:`LineStudent`'s attribute too)."""
        return self.teacher.touches

    def bind(self, env) -> None:
        self.teacher.bind(env)
        self.lines = self._poke_lines(self.teacher.table, self.teacher.workspace_radius)
        self.support = self.teacher.support()
        classes = self.support[0].classes  # the classifier's, which its weights file names
        _check_classes(self.spread_classes, classes)
        self._spread_indices = {classes.index(c) for c in self.spread_classes}

    def wrap(self, env):
        return self.teacher.wrap(env)

    def reset(self) -> None:
        self.teacher.reset()
        self.deferred = 0

    def _defers(self, hyp) -> bool:
        """Whether the state's heaviest hypothesis is one of :attr:`spread_classes`."""
        return bool(self.spread_classes) and hyp.indices[int(np.argmax(hyp.weights))] in self._spread_indices

    def __call__(self, obs: dict) -> int:
        import torch

        belief = self.teacher.observe(obs)
        if belief is None or self._defers(belief[0]):
            score, kind = self.teacher.spread_scores(), "spread"
            self.deferred += int(belief is not None)  # a chosen state it deferred at
        else:
            t = self.teacher
            row = state_record(belief[0], obs, self.lines, self.support, t.used, t.workspace_radius)
            x, _ = features({k: np.asarray(v)[None] for k, v in row.items()}, self.which, self.stats)
            with torch.no_grad():
                score = self.net(torch.as_tensor(x)).squeeze(-1)[0].numpy().astype(np.float64)
            score[self.teacher.used] = -np.inf
            kind = "chosen"
        side = int(np.argmax(score))
        self.teacher.took(side, kind)
        return side


def save_student(
    path: str | Path,
    net,
    which: str,
    stats: tuple,
    touches: int,
    meta: dict | None = None,
    n_sides: int | None = None,
    registration: str = "points",
    registration_params: dict | None = None,
    spread_classes: Sequence[str] = (),
) -> Path:
    """Writes a fitted student to ``path`` (``.pt``: the weights of its MLP, or of an
    :func:`ensemble`'s members, and the features' standardisation) and its ``.json`` sidecar (the
    kind — a :class:`LineStudent`, or with ``n_sides`` a :class:`SideStudent` on that lattice — the
    feature set, the budget, the network's shape and member count, the hypotheses'
    ``registration`` if not ``points`` and its ``registration_params`` if any, a side student's
    ``spread_classes`` if any, and ``meta``, e.g. how it was trained and what it reached)."""
    import torch

    path = Path(path).with_suffix(".pt")
    first = members(net)[0][0].weight
    torch.save(
        {
            "state_dict": net.state_dict(),
            "mean": torch.as_tensor(np.asarray(stats[0], np.float64)),
            "std": torch.as_tensor(np.asarray(stats[1], np.float64)),
        },
        path,
    )
    sidecar = {
        "algo": "SideStudent" if n_sides else "LineStudent",
        "features": which,
        "touches": int(touches),
    }
    if n_sides:
        sidecar["n_sides"] = int(n_sides)
    if registration != "points":
        sidecar["registration"] = registration
    if registration_params:
        sidecar["registration_params"] = dict(registration_params)
    if spread_classes:
        if not n_sides:
            raise ValueError("spread_classes applies to a side student (n_sides), not to a LineStudent")
        sidecar["spread_classes"] = list(spread_classes)
    sidecar |= {"width": int(first.shape[1]), "hidden": int(first.shape[0]), "members": len(members(net))}
    sidecar |= dict(meta or {})
    path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")
    return path


def load_student(
    path: str | Path,
    touches: int | None = None,
    seed: int | None = 0,
    n_sides: int | None = None,
    registration: str | None = None,
    registration_params: dict | None = None,
    spread_classes: Sequence[str] | None = None,
    settings: dict | None = None,
) -> LineStudent | SideStudent:
    """The student saved at ``path`` (see :func:`save_student`), for ``touches`` pokes (by
    default the budget it was fitted at); call its ``bind(env)`` before acting (and act through
    a side student's ``wrap(env)``). ``n_sides`` puts a side student on another lattice than its
    sidecar's: the network scores each side from that side's own features, so it scores any
    number of them. ``registration`` registers its hypotheses another way than the sidecar says
    (``fistd.recognition.recognizer.REGISTRATIONS``; the features keep their meaning, their
    poses change), and ``registration_params`` sets that registration's search over the
    sidecar's settings (``RegistrationTargets`` keywords, e.g. ``{"translations": 6}``).
    ``spread_classes`` replaces a side student's sidecar's (``()``: trust the network everywhere;
    see :class:`SideStudent`). ``settings`` replace the sidecar's keys, as a checkpoint variant's
    do (:func:`fistd.agents.evaluation.load_trained`); the arguments above apply over both."""
    import torch

    path = Path(path)
    meta = json.loads(path.with_suffix(".json").read_text()) | dict(settings or {})
    algo = meta.get("algo")
    if algo not in ("LineStudent", "SideStudent") or meta.get("features") not in FEATURE_SETS:
        raise ValueError(
            f"{path} is not a student checkpoint: its sidecar says algo {algo!r}, features "
            f"{meta.get('features')!r}; valid: LineStudent or SideStudent, one of {', '.join(FEATURE_SETS)}"
        )
    if n_sides is not None and algo != "SideStudent":
        raise ValueError(f"n_sides applies to a side student; {path} holds a {algo}")
    saved = torch.load(path, map_location="cpu", weights_only=True)
    net = from_state_dict(saved["state_dict"])
    stats = (saved["mean"].numpy(), saved["std"].numpy())
    budget = int(touches or meta["touches"])
    reg = registration or meta.get("registration", "points")
    params = dict(meta.get("registration_params", {})) | dict(registration_params or {})
    if spread_classes is not None and algo != "SideStudent":
        raise ValueError(f"spread_classes applies to a side student; {path} holds a {algo}")
    if algo == "SideStudent":
        sides = int(n_sides or meta["n_sides"])
        deferred = meta.get("spread_classes", []) if spread_classes is None else spread_classes
        return SideStudent(
            net,
            meta["features"],
            stats,
            budget,
            sides,
            reg,
            registration_params=params,
            spread_classes=deferred,
        )
    return LineStudent(
        net, meta["features"], stats, budget, seed, registration=reg, registration_params=params
    )
