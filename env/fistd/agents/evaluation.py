"""The evaluation harness shared by trained agents and scripted baselines (``agents/evaluate.py``
is its command line; the training scripts' evaluation callbacks call it too).

An evaluation runs ``episodes`` episodes of ``fistd/TactileExplore-v0`` with a given reward and
touch budget; episode ``i`` explores ``objects[i % len(objects)]`` with seed ``seed + i``, so two
policies evaluated with the same arguments meet the same objects in the same poses. Every episode
records the classifier's verdict at its end (the env always keeps its classifier here: a
recognition term of weight 0 is added when the reward has none, which changes no reward), the
grasp outcome when the reward has a grasp term, coverage, contacts, touches and the return.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fistd.agents.sides import unused_sides
from fistd.policies import POLICIES as SCRIPTED  # one list of the scripted policies
from fistd.policies import step_policy
from fistd.recognition.recognizer import SUPPORT_SET


#: Where ``trained:<name>`` looks: ``$FISTD_CHECKPOINTS``, else the repository's
#: ``agents/checkpoints`` (an editable install or a run from the checkout), else ``./agents/checkpoints``.
def checkpoints_dir() -> Path:
    import os

    if os.environ.get("FISTD_CHECKPOINTS"):
        return Path(os.environ["FISTD_CHECKPOINTS"])
    repo = Path(__file__).resolve().parents[3] / "agents" / "checkpoints"
    return repo if repo.is_dir() else Path.cwd() / "agents" / "checkpoints"


#: What a checkpoint variant (``<name>.json`` beside its base student's ``.pt``) may set over the
#: base's sidecar: the keys :func:`fistd.agents.planner_student.load_student` reads.
VARIANT_SETTINGS = ("touches", "n_sides", "registration", "registration_params", "spread_classes")


def shipped_checkpoints(ckpt: Path | None = None) -> list[str]:
    """The names ``trained:<name>`` loads from ``ckpt`` (by default :func:`checkpoints_dir`): SB3
    agents (``.zip``), planner students (``.pt``) and variants of a student (a ``.json`` alone)."""
    ckpt = checkpoints_dir() if ckpt is None else ckpt
    if not ckpt.is_dir():
        return []
    weights = {p.stem for e in ("*.zip", "*.pt") for p in ckpt.glob(e)}
    variants = {p.stem for p in ckpt.glob("*.json") if p.stem not in weights and "variant_of" in _read(p)}
    return sorted(weights | variants)


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _variant(sidecar: Path) -> tuple[Path, dict]:
    """A variant's base student and the settings it puts over the base's sidecar. A variant ships
    a measured way of running a student (e.g. which classes it defers, ``SideStudent``) without a
    second copy of its weights."""
    meta = json.loads(sidecar.read_text())
    base = sidecar.with_name(f"{meta['variant_of']}.pt")
    if not base.is_file():
        raise FileNotFoundError(f"{sidecar} is a variant of {meta['variant_of']!r}, but {base} is missing")
    settings = dict(meta.get("settings", {}))
    unknown = sorted(set(settings) - set(VARIANT_SETTINGS))
    if unknown:
        raise ValueError(f"{sidecar} sets {unknown}; valid: {', '.join(VARIANT_SETTINGS)}")
    return base, settings


#: ``top1_posterior`` is the verdict of :meth:`fistd.Recognizer.hypotheses` on the final cloud
#: (classifier and registration together; only with ``posterior=True``, else ``None``).
METRICS = (
    "top1",
    "top5",
    "confidence",
    "grasp_success",
    "coverage",
    "contacts",
    "touches_used",
    "return",
    "top1_posterior",
)


def parse_reward(text: str | Mapping[str, float]) -> str | dict[str, float]:
    """A reward as the env takes it: a name, or JSON / ``name=w,name=w`` for weighted terms."""
    if isinstance(text, Mapping):
        return {str(k): float(v) for k, v in text.items()}
    t = text.strip()
    if t.startswith("{"):
        return {str(k): float(v) for k, v in json.loads(t).items()}
    if "=" in t:
        out = {}
        for part in t.split(","):
            name, _, w = part.partition("=")
            try:
                out[name.strip()] = float(w)
            except ValueError:
                raise ValueError(
                    f"reward {text!r}: {part!r} is not name=weight (e.g. 'recognition=1,correct=1')"
                ) from None
        return out
    return t


def reward_terms(reward: str | Mapping[str, float]) -> dict[str, float]:
    return {reward: 1.0} if isinstance(reward, str) else dict(reward)


@dataclass
class LoadedPolicy:
    """A policy and the env arguments it was trained with."""

    name: str
    act: Any  # obs -> action
    reset: Any  # () -> None, at every episode start
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    wrap: Any = None  # env -> env, the wrapper the policy acts through (None: the bare env)
    bind: Any = None  # env -> None, once the env exists (a policy that needs its radii)


def load_trained(
    spec: str,
    deterministic: bool = True,
    seed: int = 0,
    touches: int | None = None,
    sides: int | None = None,
    registration_params: Mapping[str, Any] | None = None,
    spread_classes: Sequence[str] | None = None,
) -> LoadedPolicy:
    """``trained:<name>`` (a shipped checkpoint), a path to an SB3 ``.zip`` or to a planner
    student's ``.pt`` (``fistd.agents.planner_student``, deterministic; ``touches`` sets its spread
    schedule's budget, by default the one it was fitted at, and ``sides`` a side student's lattice,
    by default its sidecar's, and ``registration_params`` its registration's search settings over
    the sidecar's, ``fistd.disambiguate.Disambiguate``, and ``spread_classes`` a side student's
    classes deferred to the spread rule, instead of the sidecar's,
    ``fistd.agents.planner_student.SideStudent``); its ``.json`` sidecar (written by the training
    scripts) names the algorithm and the env arguments. With ``deterministic=False`` an
    SB3 policy's actions are sampled from its distribution (seeded)."""
    ckpt = checkpoints_dir()
    path = Path(spec)
    settings: dict = {}
    if spec.startswith("trained:"):
        name = spec.split(":", 1)[1]
        path = next(
            (ckpt / f"{name}{e}" for e in (".pt", ".zip") if (ckpt / f"{name}{e}").is_file()), ckpt / name
        )
        if not path.is_file() and "variant_of" in _read(ckpt / f"{name}.json"):
            path, settings = _variant(ckpt / f"{name}.json")
    if not path.is_file():
        known = shipped_checkpoints(ckpt)
        raise FileNotFoundError(f"no checkpoint at {path}; shipped: {', '.join(known) or 'none'}")
    if path.suffix == ".pt":
        from fistd.agents.planner_student import load_student

        student = load_student(
            path,
            touches,
            seed,
            n_sides=sides,
            registration_params=registration_params,
            spread_classes=spread_classes,
            settings=settings,
        )
        wrap = getattr(student, "wrap", None)  # a side student acts through side actions
        name = str(spec) if sides is None else f"{spec} on {sides} sides"
        if registration_params:
            settings = ", ".join(f"{k}={v}" for k, v in sorted(registration_params.items()))
            name += f" registered with {settings}"
        if spread_classes is not None:
            name += f" deferring on {', '.join(spread_classes) or 'no class'}"
        # its budget, as an SB3 sidecar's env arguments carry theirs (the demo's default)
        kwargs = {"max_touches": int(student.touches)}
        return LoadedPolicy(name, student, student.reset, kwargs, wrap=wrap, bind=student.bind)
    if registration_params:
        raise ValueError(f"registration_params applies to a planner student (.pt), not to {spec}")
    if spread_classes is not None:
        raise ValueError(f"spread_classes applies to a planner side student (.pt), not to {spec}")
    if sides is not None:  # an SB3 side agent's lattice is its action space, fixed by training
        raise ValueError(f"sides applies to a planner student (.pt) or lookahead-sides, not to {spec}")
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    algo = meta.get("algo", "PPO")
    if algo in ("RecurrentPPO", "MaskablePPO"):
        import sb3_contrib

        cls = getattr(sb3_contrib, algo)
    else:
        import stable_baselines3

        cls = getattr(stable_baselines3, algo)
    model = cls.load(str(path), device="cpu")
    if not deterministic:
        model.set_random_seed(seed)
    state: dict[str, Any] = {"lstm": None, "start": np.ones((1,), dtype=bool)}

    def act(obs):
        if algo == "RecurrentPPO":
            a, state["lstm"] = model.predict(
                obs, state=state["lstm"], episode_start=state["start"], deterministic=deterministic
            )
            state["start"] = np.zeros((1,), dtype=bool)
            return a
        if algo == "MaskablePPO":  # trained with masks over the sides (fistd.agents.sides)
            masks = unused_sides(obs["sides_used"])
            return model.predict(obs, deterministic=deterministic, action_masks=masks)[0]
        return model.predict(obs, deterministic=deterministic)[0]

    def reset():
        state["lstm"] = None
        state["start"] = np.ones((1,), dtype=bool)

    name = str(spec) if deterministic else f"{spec} (stochastic)"
    wrap = None
    if "residual" in meta:  # trained with train_ppo.py --residual: acts on the spread schedule
        from fistd.agents.residual import SpreadResidual

        scales = dict(meta["residual"])

        def wrap(env):
            return SpreadResidual(env, **scales)

    if "aim" in meta:  # trained with train_ppo.py --aim: aims spread pokes, on spread's own sides
        from fistd.agents.aim import SpreadAim

        aims = tuple(meta["aim"].get("aims", ("centre", "contacts")))
        latch = bool(meta["aim"].get("latch", False))

        def wrap(env):
            return SpreadAim(env, schedule_seed=seed, aims=aims, latch=latch)

    if "sides" in meta:  # trained with train_ppo.py --sides N: picks one of N sides per poke
        from fistd.agents.sides import SideChoice

        n_sides = int(meta["sides"]["n_sides"])

        def wrap(env):
            return SideChoice(env, n_sides)

    return LoadedPolicy(name, act, reset, dict(meta.get("env_kwargs", {})), wrap)


def load_policy(
    spec: str,
    touches: int | None,
    seed: int,
    deterministic: bool = True,
    sides: int | None = None,
    registration_params: Mapping[str, Any] | None = None,
    spread_classes: Sequence[str] | None = None,
) -> LoadedPolicy:
    """A scripted policy by name (see :data:`SCRIPTED`), a trained SB3 one (``trained:<name>``, a
    ``.zip``) or an RLlib checkpoint directory (``rllib:<dir>``, see ``fistd.agents.rllib``).
    ``sides``: the side lattice of ``lookahead-sides`` or of a planner side student (default 32,
    or the student's sidecar's); ``registration_params``: a planner student's registration search
    settings (``fistd.disambiguate.Disambiguate``); ``spread_classes``: a planner side student's
    classes deferred to the spread rule (``fistd.agents.planner_student.SideStudent``).
    ``touches`` is the budget; a scripted policy needs one, a trained one may take None (its
    own)."""
    if touches is None and spec in SCRIPTED:
        raise ValueError(f"the scripted policy {spec!r} needs a touch budget (touches >= 1)")
    if sides is not None and not (
        spec == "lookahead-sides" or spec.startswith("trained:") or spec.endswith(".pt")
    ):
        raise ValueError(f"sides applies to lookahead-sides and to planner side students, not to {spec!r}")
    if registration_params and not (spec.startswith("trained:") or spec.endswith(".pt")):
        raise ValueError(f"registration_params applies to planner students (.pt), not to {spec!r}")
    if spread_classes is not None and not (spec.startswith("trained:") or spec.endswith(".pt")):
        raise ValueError(f"spread_classes applies to planner side students (.pt), not to {spec!r}")
    if spec in SCRIPTED:
        from fistd.policies import make_policy

        if spec == "lookahead-sides" and sides is not None:
            from fistd.lookahead import SideLookahead

            p = SideLookahead(touches, n_sides=sides, seed=seed)
        else:
            p = make_policy(spec, touches, seed=seed)
        kwargs: dict[str, Any] = {}
        if spec == "strokes":
            kwargs["action_mode"] = "move"
        if spec == "max-variance":
            kwargs["observe_variance"] = True
        # a policy may need its radii from the env (bind) and act through a wrapper (wrap)
        name = spec if sides is None else f"{spec} on {sides} sides"
        return LoadedPolicy(
            name, p, p.reset, kwargs, wrap=getattr(p, "wrap", None), bind=getattr(p, "bind", None)
        )
    if spec.startswith("trained:") or spec.endswith((".zip", ".pt")):
        return load_trained(spec, deterministic, seed, touches, sides, registration_params, spread_classes)
    if spec.startswith("rllib:"):
        from fistd.agents.rllib import load_rllib

        return load_rllib(spec.split(":", 1)[1], deterministic, seed)
    raise ValueError(
        f"unknown policy {spec!r}; valid: {', '.join(SCRIPTED)}, trained:<name>, <path.zip>, <path.pt>, "
        "rllib:<checkpoint dir>"
    )


def evaluate(
    policy: str | LoadedPolicy,
    reward: str | Mapping[str, float] = "recognition",
    touches: int = 32,
    episodes: int = 24,
    seed: int = 1_000_000,
    objects: Sequence[str] = SUPPORT_SET,
    progress: bool = False,
    env_overrides: Mapping[str, Any] | None = None,
    deterministic: bool = True,
    posterior: bool = False,
    sides: int | None = None,
    registration_params: Mapping[str, Any] | None = None,
    spread_classes: Sequence[str] | None = None,
    episode_list: Sequence[tuple[int, str]] | None = None,
) -> dict[str, Any]:
    """Runs the evaluation (with ``posterior``, also the ``top1_posterior`` verdict); returns
    ``{"policy", "reward", "touches", "episodes", "mean": {...}, "ci95": {...}, "per_episode":
    [...]}`` (shares in [0, 1], ``None`` where a metric does not apply; ``ci95`` is the
    half-width 1.96·s/√n of a normal interval). Each per-episode row has the metrics, its
    ``object_id`` and ``seed``, with a grasp reward ``grasp_failure``: why the grasp failed
    (None when it held), and for a planner side student ``deferred``: its chosen states at which
    it poked the spread side instead (``spread_classes``).

    ``episode_list``: ``(seed, object_id)`` pairs to run instead of the cycle (e.g. some episodes of
    a saved run, again under another policy); ``objects`` stays the env's candidate set, which sets
    its workspace, so an episode is the same as in a run over those objects."""
    import gymnasium as gym

    import fistd  # noqa: F401

    if episode_list is not None:
        episode_list = [(int(s), str(o)) for s, o in episode_list]
        strangers = sorted({o for _, o in episode_list} - set(objects))
        if strangers:
            raise ValueError(
                f"episode_list names objects {strangers} outside objects; valid: {list(objects)}"
            )
        episodes = len(episode_list)
    if touches < 1 or episodes < 1:
        raise ValueError(f"touches and episodes must be >= 1, got {touches} and {episodes}")
    if isinstance(policy, LoadedPolicy):
        if sides is not None or registration_params or spread_classes is not None:
            raise ValueError(
                "sides, registration_params and spread_classes apply to a policy given by name, "
                "not to a LoadedPolicy"
            )
        pol = policy
    else:
        pol = load_policy(policy, touches, seed, deterministic, sides, registration_params, spread_classes)
    reward = parse_reward(reward)
    terms = reward_terms(reward)
    env_terms = dict(terms)
    # the classifier's metrics need objects it knows; others (novel objects) get None there
    recognisable = all(o in SUPPORT_SET for o in objects)
    if posterior and not recognisable:
        raise ValueError("posterior=True needs support-set objects: the posterior is over the support set")
    if recognisable and not {"recognition", "log_recognition", "correct"} & set(env_terms):
        env_terms["recognition"] = 0.0  # keeps the classifier for the metrics; adds nothing
    kwargs = dict(observe_variance=False) | pol.env_kwargs | dict(env_overrides or {})
    kwargs.update(objects=list(objects), reward=env_terms, max_touches=int(touches))
    env = gym.make("fistd/TactileExplore-v0", **kwargs)
    if pol.bind is not None:
        pol.bind(env)
    if pol.wrap is not None:
        env = pol.wrap(env)
    judge = _posterior_judge(env) if posterior else None
    has_grasp = "grasp" in terms
    rows = []
    it = range(episodes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"evaluate {pol.name}", unit="episode")
    for i in it:
        s, o = episode_list[i] if episode_list is not None else (seed + i, objects[i % len(objects)])
        obs, info = env.reset(seed=s, options={"object_id": o})
        pol.reset()
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = step_policy(env, pol.act, obs)
            ret += r
            done = term or trunc
        attempt = info.get("grasp_attempt")
        held = bool(attempt and attempt["success"])
        rows.append(
            {
                "object_id": info["object_id"],
                "seed": s,
                "top1": float(info["correct"]) if "correct" in info else None,
                "named": info["top5"][0][0] if info.get("top5") else None,  # the classifier's top-1
                "top5": float(info["in_top5"]) if "in_top5" in info else None,
                "confidence": float(info["confidence"]) if "confidence" in info else None,
                "grasp_success": float(held) if has_grasp else None,
                # why the grasp failed: the attempt's stated reason, else the trial's verdict
                "grasp_failure": None
                if not has_grasp or held
                else (attempt or {}).get("failure") or "the trial did not hold the object",
                "coverage": float(info["coverage"]),
                "contacts": float(info["n_contacts"]),
                "touches_used": float(info["touches"]),
                "return": float(ret),
                "top1_posterior": judge(obs, info["object_id"]) if judge else None,
            }
        )
        if isinstance(getattr(pol.act, "deferred", None), int):  # a planner side student
            rows[-1]["deferred"] = pol.act.deferred
    env.close()
    mean, ci = _means(rows)
    return {
        "policy": pol.name,
        "reward": reward,
        "touches": int(touches),
        "episodes": int(episodes),
        "mean": mean,
        "ci95": ci,
        "per_episode": rows,
    }


def paired_difference(result: Mapping[str, Any], baseline: Mapping[str, Any]) -> dict[str, Any]:
    """``result`` minus ``baseline``, episode by episode: two evaluations of the same episodes
    (same seed, objects and reward; the budgets may differ, e.g. a policy at 16 touches against
    spread pokes at 32). Returns ``{"against", "difference": {metric},
    "ci95": {metric}}``, the mean per-episode difference and its normal 95 % half-width
    (``None`` where a metric does not apply to both). Pairing removes the episodes' own spread,
    so the interval is much narrower than the two evaluations' separate ones."""
    a, b = result["per_episode"], baseline["per_episode"]
    if [(r["seed"], r["object_id"]) for r in a] != [(r["seed"], r["object_id"]) for r in b]:
        raise ValueError("a paired difference needs evaluations of the same episodes (seed and objects)")
    diff, ci = {}, {}
    for k in METRICS:
        applies = all(r[k] is not None for r in a + b)
        diff[k], ci[k] = mean_ci([x[k] - y[k] for x, y in zip(a, b, strict=True)] if applies else [])
    return {"against": baseline["policy"], "difference": diff, "ci95": ci}


def pool_results(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Several evaluations of one policy (same name, reward and budget) on disjoint episodes, e.g.
    shards run in separate processes, as one: their per-episode rows sorted by seed, with the mean
    and 95 % half-width recomputed over all of them. Refuses mixed policies and repeated episodes."""
    if not results:
        raise ValueError("pool_results needs at least one evaluation")
    first = results[0]
    for r in results[1:]:
        for key in ("policy", "reward", "touches"):
            if r[key] != first[key]:
                raise ValueError(f"cannot pool evaluations of different {key}: {first[key]!r} and {r[key]!r}")
    rows = sorted((row for r in results for row in r["per_episode"]), key=lambda row: row["seed"])
    keys = [(row["seed"], row["object_id"]) for row in rows]
    if len(set(keys)) != len(keys):
        repeated = next(k for k, n in Counter(keys).items() if n > 1)
        raise ValueError(
            f"the evaluations share episodes (seed {repeated[0]}, {repeated[1]}); pool disjoint ones"
        )
    mean, ci = _means(rows)
    return {key: first[key] for key in ("policy", "reward", "touches")} | {
        "episodes": len(rows),
        "mean": mean,
        "ci95": ci,
        "per_episode": rows,
    }


#: The shares :func:`by_object` breaks down.
OBJECT_METRICS = ("top1", "top5", "top1_posterior", "grasp_success")


def by_object(result: Mapping[str, Any]) -> dict[str, dict[str, float | None]]:
    """An evaluation's shares per object, in the order the objects first appear: ``{object_id:
    {"episodes": n, "top1": mean, ..., "confused_with", "confused_share"}}`` over
    :data:`OBJECT_METRICS` (``None`` where a metric does not apply), with the object the
    classifier names most often in its place and the share of episodes it does. Where an agent
    loses against a baseline is often a few objects, e.g. two models the classifier cannot tell
    apart."""
    rows: dict[str, list] = {}
    for r in result["per_episode"]:
        rows.setdefault(r["object_id"], []).append(r)
    out = {}
    for obj, rs in rows.items():
        out[obj] = {"episodes": len(rs)}
        for k in OBJECT_METRICS:
            vals = [r[k] for r in rs if r.get(k) is not None]
            out[obj][k] = float(np.mean(vals)) if vals else None
        # the object the classifier names most often instead, and in what share of the episodes
        wrong = Counter(r["named"] for r in rs if r.get("named") not in (None, obj)).most_common(1)
        out[obj]["confused_with"] = wrong[0][0] if wrong else None
        out[obj]["confused_share"] = wrong[0][1] / len(rs) if wrong else None
    return out


def _means(rows: Sequence[Mapping[str, Any]]) -> tuple[dict, dict]:
    """Per-episode rows' mean and 95 % half-width of every metric, over the rows where it applies."""
    mean, ci = {}, {}
    for k in METRICS:
        mean[k], ci[k] = mean_ci([r[k] for r in rows if r.get(k) is not None])
    return mean, ci


def mean_ci(values: Sequence[float]) -> tuple[float | None, float | None]:
    """The mean and the normal 95 % half-width 1.96·s/√n (``None`` for no values; no interval
    for one)."""
    if not values:
        return None, None
    v = np.asarray(values, np.float64)
    return float(v.mean()), (float(1.96 * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None)


def _posterior_judge(env):
    """``(final obs, true id) -> 1.0 / 0.0``: the posterior verdict
    (:func:`fistd.agents.posterior.posterior_judge`) for ``env``'s classifier and probe. The same
    rule for every policy: it reads the final observation only, not how it was gathered."""
    from fistd.agents.posterior import posterior_judge

    u = env.unwrapped
    return posterior_judge(u._init_kwargs.get("classifier_weights"), u.probe_radius, u.workspace_radius)


def summary_line(result: Mapping[str, Any]) -> str:
    """One readable line of an evaluation's means."""
    m = result["mean"]

    def pct(k):
        return "n/a" if m[k] is None else f"{100 * m[k]:.1f} %"

    p_true = "n/a" if m["confidence"] is None else f"{m['confidence']:.3f}"

    return (
        f"{result['policy']}: {result['episodes']} episodes, {result['touches']} touches: "
        f"top-1 {pct('top1')}, "
        + (f"top-1 posterior {pct('top1_posterior')}, " if m.get("top1_posterior") is not None else "")
        + f"top-5 {pct('top5')}, p(true) {p_true}, grasp {pct('grasp_success')}, "
        f"coverage {pct('coverage')}, contacts {m['contacts']:.1f}, return {m['return']:.3f}"
    )
