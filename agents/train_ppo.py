"""Train a PPO agent (stable-baselines3) to learn where to touch, on the FIST-D rewards.

    python agents/train_ppo.py --task recognition --timesteps 1000000 --seed 0
    python agents/train_ppo.py --task grasp --timesteps 300000 --out agents/checkpoints/grasp
    python agents/train_ppo.py --task coverage --timesteps 100000 --object 025_mug
    python agents/train_ppo.py --task grasp --residual --learning-rate 1e-4 --n-steps 256

--residual trains corrections to SpreadPokes' schedule instead of whole pokes (residual policy
learning, fistd.agents.residual: a zero action is a spread episode; docs/agents.md has what it
reached). --aim keeps SpreadPokes' sides and learns where to aim each poke, the workspace centre
or the contacts' centroid (fistd.agents.aim), and with --aim-check also a poke that checks the
planned grasp's finger paths (fistd.agents.grasp_check). --sides N makes each poke a choice of one of N
evenly spread sides (fistd.agents.sides);
--maskable (with --sides) trains sb3-contrib's MaskablePPO, which never picks a side already poked.

Tasks (the reward, and what an episode is):
  recognition  {"recognition": 1, "correct": 1} on the 24 support-set objects, 16 touches: the
               change in the classifier's probability of the true object every touch (a shaping
               that telescopes to p_T − 1/24), plus 1 at the end if the classifier is right;
  grasp        {"grasp": 1} on the support set, 16 touches: 1 if the grasp planned from the raw
               contacts (Alg. 2, grasp_source="raw": 7 ms an attempt) holds in the physics trial;
  grasp-ugpis  the same on the uGPIS surface (grasp_source="ugpis", the env's default: 0.2-0.8 s
               an attempt, so ~40 env steps/s on two cores);
  recognition-posterior
               {"recognition": 1} and, at the end, 1 if the posterior (classifier and
               registration, fistd.agents.posterior; evaluate.py --posterior) is right;
  combined     {"recognition": 1, "correct": 1, "grasp": 1};
  coverage     "coverage" on one object (--object), 16 touches.

The envs are the native batched env (N episodes stepped in Rust per call, fistd.agents.sb3), the
policy is MultiInputPolicy on fistd's set encoder (fistd.agents.extractor). Every --eval-every
steps the deterministic policy is evaluated on held-out seeds (fistd.agents.evaluation); the
learning curve goes to <out>.curve.csv/.png, tensorboard logs to --logdir. The model is saved to
<out>.zip with a <out>.json sidecar (algorithm, env arguments, hyper-parameters, wall time) that
agents/evaluate.py reads. Ctrl-C (or SIGTERM) stops training and still saves and evaluates.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# -- hyper-parameters -------------------------------------------------------------------------------
N_ENVS = 16
N_STEPS = 64  # per env and update: 1,024 transitions per update
BATCH_SIZE = 256
N_EPOCHS = 4
LEARNING_RATE = 3e-4
GAMMA = 0.995  # episodes are 16 touches: close to the undiscounted sum the rewards telescope to
GAE_LAMBDA = 0.95
CLIP_RANGE = 0.2
ENT_COEF = 0.0
NET_ARCH = dict(pi=[128, 128], vf=[128, 128])
# --side-scorer: the shared side scorer reads the features directly (fistd.agents.side_scorer)
SIDE_SCORER_ARCH = dict(pi=[], vf=[128, 128])
POINT_WIDTH = 64  # the set encoder's per-contact MLP width
TOUCHES = 16
# --residual: the policy corrects SpreadPokes' schedule (fistd.agents.residual); a small initial
# action noise (std e^-1 = 0.37 of the largest correction) starts it near the scripted policy
LOG_STD_RESIDUAL = -1.0

TASKS = {
    "recognition": dict(reward={"recognition": 1.0, "correct": 1.0}),
    "grasp": dict(reward={"grasp": 1.0}, grasp_source="raw"),
    "grasp-ugpis": dict(reward={"grasp": 1.0}, grasp_source="ugpis"),
    "recognition-posterior": dict(reward={"recognition": 1.0}),
    "combined": dict(reward={"recognition": 1.0, "correct": 1.0, "grasp": 1.0}),
    "coverage": dict(reward="coverage"),
}
# tasks whose episode-end reward adds the posterior verdict (fistd.agents.posterior), by weight
POSTERIOR_TASKS = {"recognition-posterior": 1.0}
PLAIN_TASKS = sorted(set(TASKS) - set(POSTERIOR_TASKS))


def env_kwargs(
    task: str, touches: int, object_id: str | None, variance: bool, probabilities: bool = False
) -> dict:
    from fistd.recognition.recognizer import SUPPORT_SET

    # A poke senses at most one contact, so a buffer of `touches` rows holds every contact.
    kw = dict(TASKS[task], max_touches=touches, n_max=touches, observe_variance=variance)
    if probabilities:
        kw["observe_probabilities"] = True
    kw["objects"] = [object_id] if object_id else list(SUPPORT_SET)
    return kw


def add_common_args(
    p: argparse.ArgumentParser,
    timesteps: int,
    n_envs: int,
    eval_every: int,
    prefix: str,
    tasks: list[str] | None = None,
) -> None:
    """The options every training script takes (checked once parsed by :func:`check_args`);
    ``--task`` among ``tasks`` (default: those without the posterior wrapper, which only this
    script applies)."""
    from fistd.agents.training import EVAL_EPISODES

    p.add_argument("--task", choices=tasks or PLAIN_TASKS, default="recognition")
    p.add_argument("--timesteps", type=int, default=timesteps)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--touches", type=int, default=TOUCHES)
    p.add_argument("--object", default=None, help="train on one object instead of the support set")
    p.add_argument("--variance", action="store_true", help="observe the variance grid (slower steps)")
    p.add_argument(
        "--probabilities",
        action="store_true",
        help="observe the classifier's probabilities of the 24 support-set classes (its belief)",
    )
    p.add_argument("--n-envs", type=int, default=n_envs)
    p.add_argument("--eval-every", type=int, default=eval_every, help="env steps between evaluations")
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=EVAL_EPISODES,
        help=f"held-out episodes per evaluation ({EVAL_EPISODES}); the best policy is kept as <out>-best",
    )
    p.add_argument(
        "--out", type=Path, default=None, help=f"checkpoint stem (default agents/runs/{prefix}<task>-s<seed>)"
    )
    p.add_argument("--logdir", type=Path, default=Path("agents/runs/tb"), help="tensorboard log folder")


def ppo_settings(
    n_steps: int = N_STEPS, learning_rate: float = LEARNING_RATE, ent_coef: float = ENT_COEF, seed: int = 0
) -> dict:
    """PPO's keyword arguments of this script's hyper-parameters (without the policy's)."""
    return dict(
        n_steps=n_steps,
        batch_size=BATCH_SIZE,
        n_epochs=N_EPOCHS,
        learning_rate=learning_rate,
        gamma=GAMMA,
        gae_lambda=GAE_LAMBDA,
        clip_range=CLIP_RANGE,
        ent_coef=ent_coef,
        seed=seed,
        device="cpu",
        verbose=0,
    )


def centre_prior(model, p: float) -> None:
    """Starts ``model``'s categorical aim policy at probability ``p`` on the centre aim (index 0)
    and the rest evenly on the others: the action head's bias is set to those log-probabilities.
    SB3 initialises that head's weights with gain 0.01, so the logits are the bias to within a
    few hundredths at the start."""
    import math

    import torch

    head = model.policy.action_net
    k = head.out_features
    with torch.no_grad():
        head.bias.copy_(torch.tensor([math.log(p)] + [math.log((1 - p) / (k - 1))] * (k - 1)))


def check_args(p: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    if a.timesteps < 1 or a.n_envs < 1 or a.touches < 1 or a.eval_every < 1 or a.eval_episodes < 1:
        p.error("--timesteps, --n-envs, --touches, --eval-every and --eval-episodes must be positive")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, timesteps=1_000_000, n_envs=N_ENVS, eval_every=100_000, prefix="", tasks=sorted(TASKS))
    p.add_argument("--recurrent", action="store_true", help="RecurrentPPO (sb3-contrib) with an LSTM")
    p.add_argument("--learning-rate", type=float, default=LEARNING_RATE, help=f"Adam step ({LEARNING_RATE})")
    p.add_argument("--n-steps", type=int, default=N_STEPS, help=f"steps per env and update ({N_STEPS})")
    p.add_argument("--ent-coef", type=float, default=ENT_COEF, help=f"entropy bonus weight ({ENT_COEF})")
    p.add_argument("--resume", type=Path, default=None, help="continue training this checkpoint (.zip)")
    p.add_argument(
        "--residual",
        action="store_true",
        help="act as corrections to SpreadPokes' schedule (residual policy learning, fistd.agents.residual)",
    )
    p.add_argument(
        "--aim",
        action="store_true",
        help="keep SpreadPokes' sides and choose each poke's aim: the centre or the contacts' "
        "centroid (Discrete(2), fistd.agents.aim)",
    )
    p.add_argument(
        "--aim-cost",
        type=float,
        default=0.0,
        metavar="C",
        help="with --aim: C off the training reward of each poke aimed elsewhere than spread's (0)",
    )
    p.add_argument(
        "--aim-check",
        action="store_true",
        help="with --aim: a third aim, a poke that checks the grasp planned on the contacts so far "
        "where its open fingers will go (Discrete(3), fistd.agents.grasp_check)",
    )
    p.add_argument(
        "--aims",
        default=None,
        metavar="NAMES",
        help="with --aim: the aims offered, comma-separated, 'centre' first, e.g. centre,check "
        "(default centre,contacts; with --aim-check centre,contacts,check)",
    )
    p.add_argument(
        "--latch-check",
        action="store_true",
        help="with --aim and the check aim: a check, once chosen, is kept for the rest of the "
        "episode (the policy decides when to start checking)",
    )
    p.add_argument(
        "--oversample",
        default=None,
        metavar="OBJ:K",
        help="K of the --n-envs env slots train on object OBJ alone, the rest on every object "
        "(SB3 DummyVecEnv of single envs instead of the native batch): a rare object whose "
        "episodes carry the signal is then seen often; the evaluations stay on every object",
    )
    p.add_argument(
        "--centre-prior",
        type=float,
        default=None,
        metavar="P",
        help="with --aim, from scratch: start with probability P on the centre aim (spread's poke), "
        "the rest split evenly over the other aims (default: uniform)",
    )
    p.add_argument(
        "--sides",
        type=int,
        default=None,
        metavar="N",
        help="act by picking one of N evenly spread sides per poke (Discrete(N), fistd.agents.sides)",
    )
    p.add_argument(
        "--maskable",
        action="store_true",
        help="with --sides: MaskablePPO (sb3-contrib), masking the sides already poked",
    )
    p.add_argument(
        "--side-scorer",
        action="store_true",
        help="with --maskable: one shared network scores every side from its own features "
        "(fistd.agents.side_scorer) instead of a linear layer of N logits",
    )
    a = p.parse_args()
    check_args(p, a)
    if not a.learning_rate > 0 or a.n_steps < 1:
        p.error("--learning-rate must be > 0 and --n-steps >= 1")
    if not a.ent_coef >= 0:
        p.error("--ent-coef must be >= 0")
    if a.sides is not None and (a.residual or a.sides < 2):
        p.error("--sides needs N >= 2 and cannot be combined with --residual")
    if a.aim and (a.residual or a.sides is not None):
        p.error("--aim chooses the aim of spread pokes: it cannot be combined with --residual or --sides")
    if (a.aim_cost and not a.aim) or not a.aim_cost >= 0:
        p.error("--aim-cost needs --aim and a value >= 0")
    if a.aim_check and not a.aim:
        p.error("--aim-check adds an aim: it needs --aim")
    if a.aims is not None:
        from fistd.agents.aim import resolve_aims

        if not a.aim or a.aim_check:
            p.error("--aims names the aims of --aim (and replaces --aim-check)")
        try:
            resolve_aims(aims=a.aims.split(","))
        except ValueError as e:
            p.error(f"--aims: {e}")
    if a.latch_check and not (a.aim_check or (a.aims and "check" in a.aims.split(","))):
        p.error("--latch-check keeps the check aim: it needs --aim-check or --aims with check")
    aim_names = a.aims.split(",") if a.aims else ["centre", "contacts", "check"][: 3 if a.aim_check else 2]
    if a.aim and a.resume is not None and a.resume.with_suffix(".json").exists():
        # the aims and the latch are the action space's meaning: a resumed policy keeps its own
        import json

        was = json.loads(a.resume.with_suffix(".json").read_text()).get("aim", {})
        old = (was.get("aims", ["centre", "contacts"]), bool(was.get("latch", False)))
        if was and old != (aim_names, a.latch_check):
            p.error(
                f"{a.resume} was trained with aims {old[0]}{' and --latch-check' if old[1] else ''}; "
                f"resume it with the same (--aims {','.join(old[0])}{' --latch-check' if old[1] else ''})"
            )
    if a.centre_prior is not None and (not a.aim or a.resume is not None or not 0 < a.centre_prior < 1):
        p.error("--centre-prior needs --aim, a fresh run (no --resume) and a probability in (0, 1)")
    oversample = None
    if a.oversample is not None:
        from fistd.recognition.recognizer import SUPPORT_SET

        obj, _, k = a.oversample.partition(":")
        if a.object is not None or obj not in SUPPORT_SET or not k.isdigit() or not 0 < int(k) < a.n_envs:
            p.error(
                f"--oversample OBJ:K needs OBJ a support-set object ({', '.join(SUPPORT_SET)}), "
                f"0 < K < --n-envs ({a.n_envs}) and no --object; got {a.oversample!r}"
            )
        oversample = (obj, int(k))
    if a.maskable and (a.sides is None or a.recurrent):
        p.error("--maskable masks sides: it needs --sides and cannot be combined with --recurrent")
    if a.side_scorer and not a.maskable:
        p.error("--side-scorer scores masked sides: it needs --sides N --maskable")

    import torch
    from fistd.agents.extractor import TactileCloudExtractor
    from fistd.agents.sb3 import make_sb3_vec_env
    from fistd.agents.training import TrainingRun, resumed_steps, stop_on_sigterm
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    torch.set_num_threads(2)
    out = a.out or Path(f"agents/runs/{a.task}-s{a.seed}")
    kw = env_kwargs(a.task, a.touches, a.object, a.variance, a.probabilities)
    if oversample is None:
        venv = make_sb3_vec_env(a.n_envs, seed=a.seed, **kw)
    else:
        import gymnasium as gym
        from stable_baselines3.common.vec_env import DummyVecEnv

        obj, k = oversample

        def slot(i: int):
            return lambda: gym.make("fistd/TactileExplore-v0", **(kw | {"objects": [obj]} if i < k else kw))

        venv = DummyVecEnv([slot(i) for i in range(a.n_envs)])
        venv.seed(a.seed)
    policy_kwargs = dict(
        features_extractor_class=TactileCloudExtractor,
        features_extractor_kwargs=dict(point_width=POINT_WIDTH),
        net_arch=NET_ARCH,
    )
    if a.residual:
        from fistd.agents.residual import AIM, TILT, vec_spread_residual

        venv = vec_spread_residual(venv, seed=a.seed)
        policy_kwargs["log_std_init"] = LOG_STD_RESIDUAL
    if a.aim:
        from fistd.agents.aim import vec_spread_aim

        venv = vec_spread_aim(venv, seed=a.seed, aim_cost=a.aim_cost, aims=aim_names, latch=a.latch_check)
    if a.sides is not None:
        from fistd.agents.sides import vec_side_choice

        venv = vec_side_choice(venv, a.sides)
    posterior_weight = POSTERIOR_TASKS.get(a.task, 0.0)
    if posterior_weight:
        from fistd.agents.posterior import vec_posterior_reward

        venv = vec_posterior_reward(venv, posterior_weight)
    venv = VecMonitor(venv)
    common = ppo_settings(a.n_steps, a.learning_rate, a.ent_coef, a.seed) | dict(
        policy_kwargs=policy_kwargs, tensorboard_log=str(a.logdir)
    )
    if a.recurrent:
        from sb3_contrib import RecurrentPPO

        algo, cls, policy = "RecurrentPPO", RecurrentPPO, "MultiInputLstmPolicy"
    elif a.maskable:
        from sb3_contrib import MaskablePPO

        algo, cls, policy = "MaskablePPO", MaskablePPO, "MultiInputPolicy"
        if a.side_scorer:
            from fistd.agents.side_scorer import SideFeatureExtractor, SideScoringPolicy

            policy = SideScoringPolicy
            policy_kwargs.update(features_extractor_class=SideFeatureExtractor, net_arch=SIDE_SCORER_ARCH)
    else:
        algo, cls, policy = "PPO", PPO, "MultiInputPolicy"
    if a.resume is not None:
        # This run's step size and entropy bonus, not the checkpoint's: they are what fine-tuning
        # changes (SB3's load would otherwise restore the saved ones and ignore the flags).
        model = cls.load(
            str(a.resume),
            env=venv,
            device="cpu",
            tensorboard_log=str(a.logdir),
            learning_rate=a.learning_rate,
            ent_coef=a.ent_coef,
        )
        model.num_timesteps = resumed_steps(a.resume, model.num_timesteps)
    else:
        model = cls(policy, venv, **common)
        if a.centre_prior is not None:
            centre_prior(model, a.centre_prior)
    meta = {
        "algo": algo,
        "task": a.task,
        "seed": a.seed,
        "hyperparameters": {k: v for k, v in common.items() if k not in ("policy_kwargs", "tensorboard_log")}
        | {"net_arch": NET_ARCH, "n_envs": a.n_envs, "point_width": POINT_WIDTH},
    }
    if oversample is not None:
        meta["oversample"] = {"object": oversample[0], "env_slots": oversample[1], "of": a.n_envs}
    if a.sides is not None:
        meta["sides"] = {"n_sides": a.sides}
    if a.side_scorer:
        meta["hyperparameters"]["net_arch"] = SIDE_SCORER_ARCH
        meta["side_scorer"] = True
    if a.aim:
        meta["aim"] = {"aims": aim_names, "cost": a.aim_cost}
        if a.latch_check:
            meta["aim"]["latch"] = True
        if a.centre_prior is not None:
            meta["aim"]["centre_prior"] = a.centre_prior
    if a.residual:
        meta["residual"] = {"tilt": TILT, "aim": AIM}
        meta["hyperparameters"]["log_std_init"] = LOG_STD_RESIDUAL
    run = TrainingRun(
        model,
        out,
        kw,
        meta,
        a.eval_every,
        resumed_from=a.resume,
        eval_episodes=a.eval_episodes,
        posterior_weight=posterior_weight,
    )
    stop_on_sigterm()
    try:
        model.learn(
            total_timesteps=a.timesteps,
            callback=run.callback(),
            progress_bar=True,
            tb_log_name=f"{a.task}-s{a.seed}",
            # A resumed model counts on from its own steps: --timesteps is how many more to train.
            reset_num_timesteps=a.resume is None,
        )
    except KeyboardInterrupt:
        print("interrupted: saving and evaluating the policy so far")
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
