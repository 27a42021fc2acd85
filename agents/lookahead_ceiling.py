"""What limits the lookahead planner: its settings, and its belief against the truth.

    python agents/lookahead_ceiling.py --episodes 1200 --seed 8000000 --sides 128 \
        --out agents/runs/lookahead-ceiling

``lookahead-sides`` (``fistd.lookahead.SideLookahead``), the teacher of the shipped planner
students, is about level with spread pokes' 32 touches with 16, and the students stay below it
(docs/agents.md). This script asks what would lift the teacher. On the same episodes (the
evaluation harness's: the support set's 24 objects in turn, seeds ``--seed`` on, reward
``recognition=1,correct=1``, 16 touches) it runs:

- ``spread32``: spread pokes with 32 touches, the goal's reference;
- ``planner``: the teacher as shipped, on ``--sides`` sides;
- its variants: ``top1`` (the utility ``top1``: whether the classifier would name the
  hypothesis' class, plus its probability), ``k8-draws4`` (8 hypotheses, 4 classifier draws),
  ``spread6`` (6 spread pokes first instead of 8), ``poses3`` (3 registered poses per candidate,
  ``Recognizer.hypotheses(poses=3)``);
- two diagnostics that read what no policy may, the env's true object and pose
  (:class:`TruthBelief`): ``true-class`` (the true class, registered on the cloud as the planner
  registers its candidates, as the only hypothesis) and ``true-pose`` (the true class at its true
  pose); ``true-pose-3mm`` (that pose moved by 3 mm and turned by 3° in random directions at every
  poke) shows how exact the pose must be.

It prints each row's top-1 (the env's verdict) and its paired difference (95 % half-width) with
the planner and with ``spread32``, and writes ``<out>.json``: every row's result, per-episode rows
included. ``--only NAME ...`` runs some rows (``spread32`` and ``planner`` always run: the
differences are against them).

    python agents/lookahead_ceiling.py --pose-cover 24

instead measures how near the true pose the registration comes (:func:`pose_cover`): after 12 of
the planner's touches on the thin objects in turn (seeds 8,100,000 on), where the true model's
lowest-loss pose puts the cloud, where the closest of its 16 refined poses does, where the one
that fits the contacts and the pokes' outcomes best does, and where the best does once each pose
is searched locally on that evidence, and where the registration on the contacts and their
normals (``registration="oriented"``) puts it, each as the mean distance (mm) from where the
true pose puts the same points.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference
from fistd.lookahead import SideLookahead
from fistd.recognition.recognizer import THIN_OBJECTS

#: The planner's variants: settings of :class:`SideLookahead`.
VARIANTS = {
    "top1": {"utility": "top1"},
    "k8-draws4": {"top_k": 8, "classifier_seeds": 4},
    "spread6": {"spread_first": 6},
    "poses3": {"poses": 3},
    "oriented": {"registration": "oriented"},
}
#: The diagnostics: what :class:`TruthBelief` gives as the belief.
TRUTHS = {"true-class": ("class", 0.0), "true-pose": ("pose", 0.0), "true-pose-3mm": ("pose", 3.0)}
#: The shipped planner students, acting on the oriented registration's hypotheses (their features
#: as fitted, the poses behind them from ``registration="oriented"``).
STUDENTS = {"student128-oriented": "lookahead-student-sides128"}
REWARD = {"recognition": 1.0, "correct": 1.0}


def world_to_model(pose7: np.ndarray) -> np.ndarray:
    """The 4×4 world → object-frame map of an ``info["object_pose"]`` (position, quaternion
    x y z w; object frame → world), the frame of a registration's transform."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(pose7[3:]).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ pose7[:3]
    return m


class TruthBelief(SideLookahead):
    """A diagnostic, not a policy: :class:`SideLookahead` whose belief at every chosen state is
    one hypothesis built from the env's truth. ``kind="class"``: the true class, registered on the
    cloud (its lowest-loss pose); ``kind="pose"``: the true class at its true pose, moved by
    ``off_mm`` mm and turned by ``off_mm`` degrees about random axes (drawn from ``seed``) at
    every poke. Everything else (spread pokes, scores) is the planner's."""

    def __init__(self, kind: str, off_mm: float = 0.0, seed: int = 0, **kwargs) -> None:
        if kind not in ("class", "pose"):
            raise ValueError(f"kind must be 'class' or 'pose', got {kind!r}")
        super().__init__(seed=seed, **kwargs)
        self.kind, self.off_mm = kind, float(off_mm)
        self._off_rng = np.random.default_rng(seed)

    def bind(self, env):
        self.env = env
        return super().bind(env)

    def _belief(self, obs):
        from fistd.recognition import Hypotheses

        belief = super()._belief(obs)
        if belief is None:
            return None
        _, pts, normals = belief
        info = self.env.unwrapped._info()
        rec, _ = self.support()
        cls = list(rec.classes).index(info["object_id"])
        if self.kind == "class":
            tf = np.asarray(rec._support().register(pts, [cls])[0][0])
        else:
            tf = world_to_model(info["object_pose"])
            if self.off_mm:
                from scipy.spatial.transform import Rotation

                axis, shift = self._off_rng.normal(size=(2, 3))
                off = np.eye(4)
                off[:3, :3] = Rotation.from_rotvec(
                    np.radians(self.off_mm) * axis / np.linalg.norm(axis)
                ).as_matrix()
                off[:3, 3] = 1e-3 * self.off_mm * shift / np.linalg.norm(shift)
                tf = off @ tf
        one = np.ones(1)
        hyp = Hypotheses([cls], [info["object_id"]], one, one, tf[None], one, np.zeros(1))
        return hyp, pts, normals


#: The objects :func:`pose_cover` cycles through: those the planner does worst on, thin or long.
THIN = THIN_OBJECTS


def _nudges(rng, n: int, centre: np.ndarray, rot_sigma: float, trans_sigma: float) -> np.ndarray:
    """``(n, 4, 4)`` small rigid motions of the tactile frame about ``centre``: rotation vectors
    of ``rot_sigma`` (rad) standard deviation, then translations of ``trans_sigma`` (m)."""
    from scipy.spatial.transform import Rotation

    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=rot_sigma, size=(n, 3))).as_matrix()
    out[:, :3, 3] = centre - out[:, :3, :3] @ centre + rng.normal(scale=trans_sigma, size=(n, 3))
    return out


def _pose_distances(pts, true, record, predictor, targets, cls: int, regs, rounds: int, samples: int):
    """:func:`pose_cover`'s four distances (m) for one state's cloud ``pts``, true pose ``true``
    (world → model), poke record, and registrations ``regs`` of class ``cls``."""
    from types import SimpleNamespace

    from fistd.recognition.recognizer import DEFAULT_RESIDUAL_SIGMA
    from scipy.spatial import cKDTree

    tfs = np.stack([np.asarray(r[0]) for r in regs])
    scales = np.array([r[1] for r in regs])
    at_truth = pts @ true[:3, :3].T + true[:3, 3]
    tree = cKDTree(targets.points(cls))

    def dist(ms: np.ndarray) -> np.ndarray:
        return np.array([np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - at_truth, axis=1).mean() for m in ms])

    def evidence(ms: np.ndarray, losses: np.ndarray | None = None, scale: float = 1.0) -> np.ndarray:
        """The hypotheses' log-weight of each pose: the contact fit plus the pokes' outcomes."""
        if losses is None:  # the Eq. 1 loss of each pose, as the registration computes it
            d, _ = tree.query((pts @ ms[:, :3, :3].transpose(0, 2, 1) + ms[:, None, :3, 3]).reshape(-1, 3))
            losses = (d.reshape(len(ms), -1) ** 2).mean(axis=1) / scale**2
        poses = SimpleNamespace(indices=[cls] * len(ms), transforms=ms)
        return -len(pts) * losses / (2 * DEFAULT_RESIDUAL_SIGMA**2) + record.log_likelihood(predictor, poses)

    score = evidence(tfs, np.array([x[2] for x in regs]))
    rng, centre = np.random.default_rng(0), pts.mean(axis=0)
    searched, searched_score = [], []
    for m, scale in zip(tfs, scales, strict=True):
        best, best_score = m, evidence(m[None], scale=scale)[0]
        rot, trans = np.radians(6.0), 6e-3
        for _ in range(rounds):
            cand = best[None] @ _nudges(rng, samples, centre, rot, trans)
            sc = evidence(cand, scale=scale)
            j = int(np.argmax(sc))
            if sc[j] > best_score:
                best, best_score = cand[j], sc[j]
            rot, trans = rot / 2, trans / 2
        searched.append(best)
        searched_score.append(best_score)
    d, ds = dist(tfs), dist(np.array(searched))
    return d[0], d.min(), d[int(np.argmax(score))], ds[int(np.argmax(searched_score))]


def _oriented_distance(pts, normals, true, targets, cls: int) -> float:
    """:func:`pose_cover`'s fifth distance (m): the lowest-loss pose of the registration on the
    contacts and their normals (``RegistrationTargets.register_oriented``, default settings)."""
    m = np.asarray(targets.register_oriented(pts, normals, [cls], 1)[0][0][0])
    return float(
        np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - (pts @ true[:3, :3].T + true[:3, 3]), axis=1).mean()
    )


def pose_cover(
    states: int, refine: int = 16, touches: int = 12, sides: int = 128, rounds: int = 4, samples: int = 48
) -> np.ndarray:
    """``(states, 5)``: for each state (after ``touches`` of the planner's pokes on :data:`THIN`'s
    objects in turn, seeds 8,100,000 on), the mean distance (mm) between the cloud's points mapped
    into the true model's frame by a registered pose and by the true pose, for the lowest-loss
    pose, the closest of ``refine`` refined poses, the one of highest evidence (the contact fit
    plus the poke outcomes' likelihood, as the hypotheses are weighed, ``fistd.disambiguate``),
    and the one of highest evidence once each pose is searched locally on that evidence
    (``rounds`` rounds of ``samples`` nudges, 6° and 6 mm standard deviation, halved each round;
    seeded per state): a first try at the pose inference the planner lacks; and the
    lowest-loss pose of the registration on the contacts and their normals (``oriented``)."""
    import fistd  # noqa: F401
    import gymnasium as gym
    from fistd.agents.evaluation import step_policy
    from fistd.recognition.recognizer import SUPPORT_SET

    env = gym.make(
        "fistd/TactileExplore-v0", objects=list(SUPPORT_SET), observe_variance=False, max_touches=16
    )
    out = []
    for e in range(states):
        obj, seed = THIN[e % len(THIN)], 8_100_000 + e
        p = SideLookahead(16, n_sides=sides, seed=seed)
        p.bind(env)
        wrapped = p.wrap(env)
        obs, info = wrapped.reset(seed=seed, options={"object_id": obj})
        p.reset()
        for _ in range(touches):
            obs, *_ = step_policy(wrapped, p, obs)
        _, pts, normals = p.belief
        rec, predictor = p.support()
        cls = list(rec.classes).index(obj)
        regs = rec._support().configure(refine=refine).register_poses(pts, [cls], refine)[0]
        true = world_to_model(info["object_pose"])
        row = _pose_distances(pts, true, p.record, predictor, rec._support(), cls, regs, rounds, samples)
        row = (*row, _oriented_distance(pts, normals, true, rec._support(), cls))
        out.append(row)
        print(
            f"{obj:24s} lowest loss {1e3 * row[0]:6.1f} mm, closest {1e3 * row[1]:6.1f}, "
            f"best evidence {1e3 * row[2]:6.1f}, searched {1e3 * row[3]:6.1f}, oriented {1e3 * row[4]:6.1f}",
            flush=True,
        )
    env.close()
    return 1e3 * np.array(out)


def policy(name: str, sides: int, seed: int) -> str | LoadedPolicy:
    """The row ``name`` as the harness runs it."""
    if name == "spread32":
        return "spread"
    if name in STUDENTS:
        from fistd.agents.evaluation import checkpoints_dir
        from fistd.agents.planner_student import load_student

        path = checkpoints_dir() / f"{STUDENTS[name]}.pt"
        st = load_student(path, 16, seed, n_sides=sides, registration="oriented")
        return LoadedPolicy(name, st, st.reset, {}, wrap=st.wrap, bind=st.bind)
    if name in TRUTHS:
        kind, off = TRUTHS[name]
        p = TruthBelief(kind, off, seed=seed, touches=16, n_sides=sides)
    else:
        p = SideLookahead(16, n_sides=sides, seed=seed, **VARIANTS.get(name, {}))
    return LoadedPolicy(name, p, p.reset, {}, wrap=p.wrap, bind=p.bind)


def main() -> int:
    rows = ["spread32", "planner", *VARIANTS, *TRUTHS, *STUDENTS]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=8_000_000, help="first episode's seed (8000000)")
    ap.add_argument("--sides", type=int, default=128, help="the planner's side lattice (128)")
    ap.add_argument("--only", nargs="+", choices=rows, help="rows to run (spread32 and planner always run)")
    ap.add_argument("--out", type=Path, default=Path("agents/runs/lookahead-ceiling"))
    ap.add_argument("--pose-cover", type=int, metavar="STATES", help="measure the registered poses instead")
    args = ap.parse_args()
    if args.pose_cover:
        d = pose_cover(args.pose_cover, sides=args.sides)
        med, within = np.median(d, axis=0), (d < 5).sum(axis=0)
        print(
            "columns: lowest loss, closest of 16, best evidence, best evidence after the local search, "
            "oriented (the contacts and their normals)"
        )
        print(f"median (mm): {', '.join(f'{x:.1f}' for x in med)}")
        print(f"within 5 mm: {', '.join(str(x) for x in within)} of {len(d)}")
        return 0
    wanted = ["spread32", "planner"] + [r for r in rows[2:] if not args.only or r in args.only]
    results, walls = {}, {}
    for name in wanted:
        t0 = time.time()
        touches = 32 if name == "spread32" else 16
        results[name] = evaluate(
            policy(name, args.sides, args.seed), REWARD, touches, args.episodes, args.seed
        )
        walls[name] = time.time() - t0
        print(f"{name}: top-1 {100 * results[name]['mean']['top1']:.2f} % ({walls[name]:.0f} s)", flush=True)
    print("\n| row | top-1 | minus planner | minus spread32 | wall |\n|---|---|---|---|---|")
    for name in wanted:
        cells = []
        for ref in ("planner", "spread32"):
            if ref == name:
                cells.append("")
                continue
            d = paired_difference(results[name], results[ref])
            cells.append(f"{100 * d['difference']['top1']:+.2f} ± {100 * d['ci95']['top1']:.2f}")
        top1 = 100 * results[name]["mean"]["top1"]
        print(f"| {name} | {top1:.2f} % | {cells[0]} | {cells[1]} | {walls[name]:.0f} s |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"episodes": args.episodes, "seed": args.seed, "sides": args.sides, "wall_s": walls}
    args.out.with_suffix(".json").write_text(json.dumps({"meta": meta, "results": results}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
