"""How much of the lookahead planner's choice a network can predict, and from what.

    python agents/probe_lookahead.py --out agents/runs/probe-lookahead
    python agents/probe_lookahead.py --data agents/runs/probe-lookahead.npz \
        --features model-frame observation answer --rollout 480 --out agents/runs/probe-lookahead-lattice
    python agents/probe_lookahead.py --data agents/runs/probe-lookahead.npz \
        --features model-frame observation --rollout 480 --rollout-lines 192 \
        --out agents/runs/probe-lookahead-free

``agents/imitate_lookahead.py`` found that the side scorer, reading the observation, does not
predict ``SideLookahead``'s choices (docs/agents.md). This script asks whether it would if it
also saw what the planner works from: the support set's registered hypotheses, and the contact
each would give on each side (``fistd._core.ProbePredictor.contacts``, as the planner predicts
it) — everything but the classifier's response to that contact, the part the planner adds.

It rolls the teacher out (``--episodes`` episodes of 16 touches on the 32-side lattice, seeds
10,000,000 on, in spawned workers) and keeps every "chosen" state: the teacher's score of each
side, the observation, the top 5 hypotheses (weights, classes, registrations) and the predicted
contacts. Then, for each feature set, one MLP shared by the sides (a logit per side from that
side's features, masked to the unused sides) is fitted to the teacher's scores as a distribution,
``softmax(score / tau)``, every tenth episode held out, and scored there: the cross-entropy
against a uniform choice's and the least possible (the targets' entropy), how often its argmax is
the teacher's (and a random side's rate), and its pick's regret in the teacher's score against a
random unused side's (``recovered``: the share of that regret the fit removes; the teacher's own
pick has none; it is also given per true object, on the fitted and the held-out states, beside
the teacher's gap there: its best side's score above a random unused side's). The feature sets,
per side, are ``fistd.agents.planner_student``'s (its module doc): ``observation``,
``hypotheses``, ``model-frame``, ``all``, and ``answer``, a diagnostic. ``--objects`` runs the
teacher on some support-set objects only (more states of the ones a student does worst on; pass
both saved files to ``--data`` to fit on them together).

With ``--rollout N`` each fitted student also acts (:class:`SideStudent`: the teacher's spread
pokes, then its own argmax over the unused sides, the features computed online) on ``N`` of the
evaluation harness's held-out episodes, paired against spread pokes at the budget and at twice
it, beside two untrained controls on the lattice (:class:`LatticeControl`), so the offline
figures can be checked against top-1; with ``--rollout-lines M`` the students choose among ``M``
fresh lines per poke instead of the lattice's sides (:class:`FreeLineStudent`). The states,
hypotheses and predictions are saved to ``<out>.npz`` (``--data`` refits them), the figures to
``<out>.json``.

With ``--teacher lines`` the teacher is ``lookahead`` itself (:class:`LineTeacher`: its spread
pokes, then the best of 192 fresh lines per poke), each state keeps its candidates, and the
students act as it does (:class:`LineStudent`); ``--dagger R`` then rolls the student out ``R``
times (``--dagger-episodes`` each), labels its states by ``lookahead`` and refits on all of them
(DAgger), and ``--save PATH`` writes the last student as a checkpoint that ``agents/evaluate.py
--policy trained:<name>`` (or ``PATH.pt``) loads (a lattice student too, without ``--rollout-lines``):

    python agents/probe_lookahead.py --teacher lines --episodes 1600 --first-seed 11000000 \
        --features model-frame observation --rollout 480 --out agents/runs/probe-lookahead-lines
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
from fistd.agents.planner_student import (
    FEATURE_SETS,
    LineStudent,
    LineTeacher,
    SideStudent,
    ensemble,
    features,
    from_state_dict,
    mlp,
    save_student,
    state_record,
)
from fistd.recognition.recognizer import REGISTRATIONS
from imitate_lookahead import DATA_SEED, entropy, pick_regret, teacher_targets


def _setup(touches: int, n_sides: int, registration: str = "points"):
    """The teacher's env (side choice, ``train_ppo.py``'s recognition task of ``touches``), the
    teacher bound to it, its objects, the lattice's poke lines and the support set."""
    import fistd  # noqa: F401
    import gymnasium as gym
    import train_ppo as tp
    from fistd.disambiguate import poke_lines
    from fistd.lookahead import SideLookahead

    kw = tp.env_kwargs("recognition", touches, None, False, True)
    env = gym.make("fistd/TactileExplore-v0", **kw)
    teacher = SideLookahead(touches, n_sides=n_sides, registration=registration).bind(env)
    lines = poke_lines(teacher.table, teacher.workspace_radius)
    return (
        teacher.wrap(env),
        teacher,
        list(kw["objects"]),
        lines,
        teacher.support(),
    )


def _rollouts(job: dict) -> dict:
    """One worker's teacher episodes: every chosen state's scores, observation, hypotheses and
    predicted contacts (and, with the line teacher, its candidates and pokes so far)."""
    import torch

    torch.set_num_threads(1)
    reg = job["registration"]
    env, teacher, objects, lines, support = _setup(job["touches"], job["n_sides"], reg)
    objects = job.get("objects") or objects  # --objects: the teacher's episodes on these only
    rec = support[0]
    if job["teacher"] == "lines":  # lookahead itself, in the env's own poke actions
        env = env.unwrapped
        teacher = LineTeacher(job["touches"], seed=job["seeds"][0], registration=reg).bind(env)
    elif job["teacher"] == "student":  # DAgger: a fitted student acts, lookahead labels its states
        env, (which, stats, state_dict) = env.unwrapped, job["student"]
        net = from_state_dict(state_dict)
        teacher = LineStudent(
            net, which, stats, job["touches"], seed=job["seeds"][0], label=True, registration=reg
        ).bind(env)
    rows: dict[str, list] = {}
    for seed in job["seeds"]:
        truth = objects[seed % len(objects)]
        obs, _ = env.reset(seed=seed, options={"object_id": truth})
        teacher.reset()
        done = False
        while not done:
            if job["teacher"] in ("lines", "student"):
                action, row = teacher(obs), teacher.chosen
            else:
                scores, kind = teacher.side_scores(obs)
                row = None
                if kind == "chosen":
                    t = teacher
                    row = state_record(t.belief[0], obs, lines, support, t.used, t.workspace_radius)
                    row["scores"] = scores
                action = int(np.argmax(scores))
                teacher.took(action, kind)
            if row is not None:
                row |= {"episode": seed, "truth": rec.classes.index(truth)}
                for k, v in row.items():
                    v = np.asarray(v)
                    rows.setdefault(k, []).append(v.astype(np.float32) if v.ndim >= 2 else v)
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc
    env.close()
    return {k: np.stack(v) for k, v in rows.items()}


def collect(
    episodes: int,
    first_seed: int,
    workers: int,
    touches: int,
    n_sides: int,
    teacher: str,
    student=None,
    registration: str = "points",
    objects: list[str] | None = None,
) -> dict:
    """The chosen states of ``episodes`` episodes from seed ``first_seed`` on, in ``workers``
    spawned workers: of the lattice teacher (``teacher`` "sides"), of ``lookahead`` ("lines"), or
    of a fitted line student labelled by ``lookahead`` ("student"; ``student`` is ``(feature set,
    stats, the MLP's state dict)``), their hypotheses registered by ``registration``; episode
    ``seed`` is on ``objects[seed % len(objects)]`` (default: the support set)."""
    seeds = np.arange(first_seed, first_seed + episodes)
    jobs = [
        {
            "seeds": [int(s) for s in c],
            "touches": touches,
            "n_sides": n_sides,
            "teacher": teacher,
            "student": student,
            "registration": registration,
            "objects": list(objects) if objects else None,
        }
        for c in np.array_split(seeds, workers)
        if len(c)
    ]
    with mp.get_context("spawn").Pool(workers) as pool:
        parts = [p for p in pool.map(_rollouts, jobs) if "scores" in p]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def fit_and_score(
    x: np.ndarray, d: dict, tau: float, epochs: int, hidden: int, seed: int, n_members: int = 1
):
    """Fits the shared per-side MLP to the teacher's targets on nine tenths of the episodes and
    scores it on the held-out tenth (module doc); returns ``(figures, the fitted MLP)``. With
    ``n_members`` > 1 that many MLPs are fitted, from seeds ``seed``, ``seed + 1``, …, and the
    student is their :func:`ensemble` (the mean logit), scored as one."""
    import torch

    scores = d["scores"]
    free = np.isfinite(scores)
    targets = teacher_targets(scores, np.full(len(scores), "chosen"), tau)
    held = d["episode"] % 10 == 9
    xt, tt, mt = torch.as_tensor(x), torch.as_tensor(targets, dtype=torch.float32), torch.as_tensor(free)

    def log_probs(net, idx):
        return torch.log_softmax(net(xt[idx]).squeeze(-1).masked_fill(~mt[idx], -1e9), dim=1)

    def cross_entropy(net, idx):
        lp = log_probs(net, idx)
        return -(tt[idx] * torch.where(tt[idx] > 0, lp, torch.zeros_like(lp))).sum(dim=1).mean()

    fit_idx, val_idx = np.flatnonzero(~held), np.flatnonzero(held)
    nets = []
    for s in range(seed, seed + n_members):
        torch.manual_seed(s)
        rng = np.random.default_rng(s)
        net = mlp(x.shape[-1], hidden)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        for _ in range(epochs):
            for b in np.array_split(rng.permutation(fit_idx), max(1, len(fit_idx) // 256)):
                loss = cross_entropy(net, b)
                opt.zero_grad()
                loss.backward()
                opt.step()
        nets.append(net)
    net = ensemble(nets)
    with torch.no_grad():
        fit_ce, val_ce = cross_entropy(net, fit_idx).item(), cross_entropy(net, val_idx).item()
        pick = log_probs(net, val_idx).argmax(dim=1).numpy()
        fit_pick = log_probs(net, fit_idx).argmax(dim=1).numpy() if "truth" in d else None
    s, f = scores[val_idx], free[val_idx]
    regret, regret_uniform = pick_regret(s, pick)
    row = {
        "width": int(x.shape[-1]),
        "members": n_members,
        "fit_cross_entropy": fit_ce,
        "val_cross_entropy": val_ce,
        "val_uniform": float(np.log(f.sum(axis=1)).mean()),
        "val_target_entropy": float(entropy(targets[val_idx]).mean()),
        "val_agreement": float((pick == s.argmax(axis=1)).mean()),
        "val_agreement_random": float((1.0 / f.sum(axis=1)).mean()),
        "val_regret": regret,
        "val_regret_uniform": regret_uniform,
        "recovered": 1.0 - regret / regret_uniform,
    }
    if "truth" in d:  # per true object: where the features do or do not predict the teacher's choice
        row["val_recovered_per_object"] = recovered_per_object(scores[val_idx], pick, d["truth"][val_idx])
        row["fit_recovered_per_object"] = recovered_per_object(scores[fit_idx], fit_pick, d["truth"][fit_idx])
    return row, net


def teacher_gap_per_object(scores: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """``{object id: how far the teacher's best side is above a random unused side's score}``,
    averaged over the states of each true object: what a student's choice can gain there."""
    from fistd.recognition.recognizer import SUPPORT_SET

    free = np.isfinite(scores)
    gap = scores.max(axis=1) - np.where(free, scores, 0.0).sum(axis=1) / free.sum(axis=1)
    return {SUPPORT_SET[int(c)]: round(float(gap[truth == c].mean()), 4) for c in np.unique(truth)}


def recovered_per_object(scores: np.ndarray, pick: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """``{object id: the share of a random unused side's regret that the picks remove}`` over the
    states of each true object (support-set indices ``truth``); 1 is the teacher's own pick, 0 a
    random side's, below 0 worse than random."""
    from fistd.recognition.recognizer import SUPPORT_SET

    out = {}
    for c in np.unique(truth):
        m = truth == c
        regret, uniform = pick_regret(scores[m], pick[m])
        out[SUPPORT_SET[int(c)]] = round(1.0 - regret / uniform, 3) if uniform > 0 else None
    return out


class FreeLineStudent(SideStudent):
    """:class:`SideStudent` whose chosen pokes are the best of ``lines`` lines through the
    centre from evenly spread sides under a fresh rotation (as ``lookahead``'s candidates), not
    the lattice's unused sides; it acts in the env itself. Its spread pokes are the lattice's."""

    def __init__(self, net, which: str, stats: tuple, touches: int, n_sides: int, lines: int, seed: int = 0):
        super().__init__(net, which, stats, touches, n_sides)
        self.n_lines, self.rng = int(lines), np.random.default_rng(seed)

    def wrap(self, env):
        return env

    def reset(self) -> None:
        super().reset()
        self.poked: list[np.ndarray] = []

    def __call__(self, obs: dict) -> np.ndarray:
        import torch
        from fistd.policies import _quat_matrix, fibonacci_directions, poke_action

        t = self.teacher
        if t.observe(obs) is None:
            side = int(np.argmax(t.spread_scores()))
            t.took(side, "spread")
            self.poked.append(t.dirs[side])
            return t.table[side]
        q = self.rng.normal(size=4)
        dirs = fibonacci_directions(self.n_lines) @ _quat_matrix(q / np.linalg.norm(q)).T
        actions = np.stack([poke_action(u) for u in dirs])
        lines = self._poke_lines(actions, t.workspace_radius)
        row = state_record(t.belief[0], obs, lines, self.support, np.zeros(self.n_lines), t.workspace_radius)
        row |= {"dirs": dirs, "poked": np.array(self.poked).reshape(-1, 3)}
        x, _ = features({k: np.asarray(v)[None] for k, v in row.items()}, self.which, self.stats)
        with torch.no_grad():
            j = int(self.net(torch.as_tensor(x)).squeeze(-1)[0].argmax())
        t.log.append("chosen")
        t._act(actions[j])  # the record of poke outcomes reads this line at the next observe
        self.poked.append(dirs[j])
        return actions[j]


class LatticeControl:
    """An untrained control on the lattice: the teacher's 8 spread pokes, then the farthest
    unused side again (``"farthest"``: spread over the lattice for the whole budget) or a uniformly
    random unused one (``"random"``)."""

    def __init__(self, mode: str, touches: int, n_sides: int, seed: int = 0) -> None:
        from fistd.lookahead import SideLookahead

        self.mode, self.rng = mode, np.random.default_rng(seed)
        self.teacher = SideLookahead(touches, n_sides=n_sides)
        self.bind, self.wrap, self.reset = self.teacher.bind, self.teacher.wrap, self.teacher.reset

    def __call__(self, obs: dict) -> int:
        t = self.teacher
        if len(t.log) < t.spread_first or self.mode == "farthest":
            score = t.spread_scores()
        else:
            score = np.where(t.used, -np.inf, self.rng.random(t.n_sides))
        side = int(np.argmax(score))
        t.took(side, "spread")
        return side


REWARD = {"recognition": 1.0, "correct": 1.0}


def rollout(student: SideStudent | LineStudent, touches: int, episodes: int, baselines: dict) -> dict:
    """The student's top-1 on the harness's held-out episodes (seeds 1,000,000 on, the support
    set), under the recognition task's reward, and paired against each of ``baselines`` (harness
    results on the same episodes, by name)."""
    from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference

    wrap = getattr(student, "wrap", None)  # a line student acts in the env's own pokes
    pol = LoadedPolicy(f"probe:{student.which}", student, student.reset, {}, wrap=wrap, bind=student.bind)
    ev = evaluate(pol, REWARD, touches, episodes, 1_000_000)
    row = {"rollout_episodes": episodes, "rollout_top1": ev["mean"]["top1"]}
    row["rollout_top1_ci95"] = ev["ci95"]["top1"]
    for name, base in baselines.items():
        diff = paired_difference(ev, base)
        row[f"rollout_top1_minus_{name}"] = diff["difference"]["top1"]
        row[f"rollout_top1_minus_{name}_ci95"] = diff["ci95"]["top1"]
    return row


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=2400, help="teacher episodes (2400)")
    p.add_argument("--touches", type=int, default=16)
    p.add_argument("--sides", type=int, default=32)
    p.add_argument("--features", nargs="+", choices=FEATURE_SETS, default=list(FEATURE_SETS))
    p.add_argument("--tau", type=float, default=0.01, help="temperature of the teacher's scores (0.01)")
    p.add_argument("--epochs", type=int, default=20, help="passes over the fitted states (20)")
    p.add_argument("--hidden", type=int, default=256, help="width of the MLP's two layers (256)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--members",
        type=int,
        default=1,
        help="fit this many MLPs from seeds --seed, --seed + 1, ... and act on their mean logit (1)",
    )
    p.add_argument(
        "--data", type=Path, nargs="+", default=None, help="saved <out>.npz files, instead of new rollouts"
    )
    p.add_argument(
        "--first-seed", type=int, default=DATA_SEED, help=f"the teacher's first episode seed ({DATA_SEED:,})"
    )
    p.add_argument(
        "--rollout",
        type=int,
        default=0,
        help="also run each fitted student on this many held-out episodes (seeds 1,000,000 on; 0)",
    )
    p.add_argument(
        "--rollout-lines",
        type=int,
        default=0,
        help="with --rollout: choose among this many fresh lines per poke (lookahead's 192), not the lattice",
    )
    p.add_argument(
        "--teacher",
        choices=("sides", "lines"),
        default="sides",
        help="sides: lookahead-sides on the lattice (default); lines: lookahead among 192 fresh lines",
    )
    p.add_argument(
        "--dagger",
        type=int,
        default=0,
        help="with a line teacher and one feature set: DAgger rounds after the fit, each rolling the "
        "student out and refitting on every state so far, labelled by lookahead (0)",
    )
    p.add_argument("--dagger-episodes", type=int, default=800, help="student episodes per DAgger round (800)")
    p.add_argument(
        "--save",
        type=Path,
        default=None,
        help="with one feature set: write the fitted student here (.pt)",
    )
    p.add_argument(
        "--registration",
        choices=REGISTRATIONS,
        default="points",
        help="how the teacher's and the students' hypotheses are registered: points (Section III-A, "
        "the default) or oriented (the contacts and their normals)",
    )
    p.add_argument(
        "--objects",
        nargs="+",
        default=None,
        metavar="ID",
        help="the teacher's episodes on these support-set objects only (default: all 24); more "
        "states of the objects a student does worst on, to add to a full run's with --data",
    )
    p.add_argument("--out", type=Path, default=Path("agents/runs/probe-lookahead"))
    a = p.parse_args()
    from fistd.recognition.recognizer import SUPPORT_SET

    unknown = sorted(set(a.objects or ()) - set(SUPPORT_SET))
    if unknown:
        p.error(f"--objects: not in the support set: {', '.join(unknown)}; valid: {', '.join(SUPPORT_SET)}")
    if min(a.episodes, a.touches, a.sides, a.epochs, a.hidden, a.workers, a.members) < 1 or not a.tau > 0:
        p.error(
            "--episodes, --touches, --sides, --epochs, --hidden, --workers and --members must be >= 1, "
            "--tau > 0"
        )
    if a.rollout < 0 or a.rollout_lines < 0:
        p.error("--rollout and --rollout-lines must be >= 0")
    if (a.dagger or a.save) and len(a.features) != 1:
        p.error("--dagger and --save take one feature set (--features)")
    if a.dagger < 0 or a.dagger_episodes < 1:
        p.error("--dagger must be >= 0 and --dagger-episodes >= 1")
    for path in a.data or []:
        if not path.is_file():
            p.error(f"--data: no file {path}")
    t0 = time.perf_counter()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    if a.data is not None:
        parts = [dict(np.load(path)) for path in a.data]
        d = {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
    else:
        d = collect(
            a.episodes,
            a.first_seed,
            a.workers,
            a.touches,
            a.sides,
            a.teacher,
            registration=a.registration,
            objects=a.objects,
        )
        np.savez_compressed(a.out.with_suffix(".npz"), **d)
    lines_data = "dirs" in d  # the line teacher's states: its students act as it does
    if a.dagger and not lines_data:
        p.error("--dagger needs a line teacher's data (--teacher lines)")
    if a.save and a.rollout_lines:
        p.error("--save writes a lattice or line student, not a free-line one (--rollout-lines)")
    if lines_data and a.rollout_lines:
        p.error("--rollout-lines is for the lattice teacher's data; line students choose among their lines")
    heaviest_true = float((d["classes"][:, 0] == d["truth"]).mean())
    report = {
        "states": len(d["scores"]),
        "episodes": len(np.unique(d["episode"])),
        "heaviest_hypothesis_true": heaviest_true,
        "teacher_gap_per_object": teacher_gap_per_object(d["scores"], d["truth"]),
        "collect_seconds": round(time.perf_counter() - t0, 1),
        "fits": {},
    }
    print(json.dumps({k: v for k, v in report.items() if k != "fits"}), flush=True)
    baselines = {}
    if a.rollout:  # spread pokes on the same episodes, at the budget and at twice it
        from fistd.agents.evaluation import LoadedPolicy, evaluate, paired_difference

        for t in (a.touches, 2 * a.touches):
            baselines[f"spread{t}"] = evaluate("spread", REWARD, t, a.rollout, 1_000_000)
            report[f"spread{t}_top1"] = baselines[f"spread{t}"]["mean"]["top1"]
        for mode in () if lines_data else ("farthest", "random"):  # the lattice without learning
            control = LatticeControl(mode, a.touches, a.sides, a.seed)
            pol = LoadedPolicy(f"lattice-{mode}", control, control.reset, {}, control.wrap, control.bind)
            ev = evaluate(pol, REWARD, a.touches, a.rollout, 1_000_000)
            diff = paired_difference(ev, baselines[f"spread{a.touches}"])
            report[f"lattice_{mode}_top1"] = ev["mean"]["top1"]
            report[f"lattice_{mode}_top1_minus_spread{a.touches}"] = diff["difference"]["top1"]
            report[f"lattice_{mode}_top1_minus_spread{a.touches}_ci95"] = diff["ci95"]["top1"]
    for which in a.features:
        t = time.perf_counter()
        x, stats = features(d, which)
        row, net = fit_and_score(x, d, a.tau, a.epochs, a.hidden, a.seed, a.members)
        row["seconds"] = round(time.perf_counter() - t, 1)
        next_seed = int(d["episode"].max()) + 1
        for r in range(a.dagger):  # the student's own states, labelled by lookahead, then a refit
            t = time.perf_counter()
            state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            new = collect(
                a.dagger_episodes,
                next_seed,
                a.workers,
                a.touches,
                a.sides,
                "student",
                (which, stats, state),
                a.registration,
            )
            next_seed += a.dagger_episodes
            d = {k: np.concatenate([d[k], new[k].astype(d[k].dtype)]) for k in d}
            x, stats = features(d, which)
            fit, net = fit_and_score(x, d, a.tau, a.epochs, a.hidden, a.seed, a.members)
            row.setdefault("dagger", []).append(
                fit | {"states": len(d["scores"]), "seconds": round(time.perf_counter() - t, 1)}
            )
            print(json.dumps({"features": which, "dagger_round": r + 1} | row["dagger"][-1]), flush=True)
        if a.dagger:
            np.savez_compressed(a.out.with_name(a.out.name + "-dagger.npz"), **d)
        if a.rollout:
            t = time.perf_counter()
            student = SideStudent(net, which, stats, a.touches, a.sides, a.registration)
            if lines_data:
                student = LineStudent(net, which, stats, a.touches, a.seed, registration=a.registration)
            elif a.rollout_lines:
                student = FreeLineStudent(net, which, stats, a.touches, a.sides, a.rollout_lines, a.seed)
            row |= rollout(student, a.touches, a.rollout, baselines)
            row["rollout_seconds"] = round(time.perf_counter() - t, 1)
        report["fits"][which] = row
        if a.save:
            meta = {
                "states": len(d["scores"]),
                "episodes": len(np.unique(d["episode"])),
                "dagger_rounds": a.dagger,
            }
            meta |= {k: v for k, v in row.items() if k.startswith("rollout") or k.startswith("val_")}
            sides = None if lines_data else a.sides
            path = save_student(a.save, net, which, stats, a.touches, meta, sides, a.registration)
            print(f"saved {path}", flush=True)
        print(json.dumps({"features": which} | row), flush=True)
    a.out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
