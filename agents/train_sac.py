"""Train a SAC agent (stable-baselines3, off-policy) on the FIST-D rewards.

    python agents/train_sac.py --task recognition --timesteps 100000 --seed 0

The tasks, envs, policy network, evaluation and checkpoints are those of agents/train_ppo.py (see
its docstring); SAC learns from a replay buffer, one gradient step per --train-freq env steps
across the --n-envs envs, which makes it far more sample-efficient per env step and far slower per
second than PPO here. Ctrl-C (or SIGTERM) stops training and still saves and evaluates.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from train_ppo import NET_ARCH, POINT_WIDTH, add_common_args, check_args, env_kwargs

# -- hyper-parameters -------------------------------------------------------------------------------
N_ENVS = 8
BUFFER_SIZE = 200_000
LEARNING_STARTS = int(os.environ.get("FISTD_SAC_LEARNING_STARTS", 2_000))  # (tests shorten it)
BATCH_SIZE = 256
LEARNING_RATE = 3e-4
GAMMA = 0.995
TAU = 0.005
TRAIN_FREQ = 1  # gradient steps after every batch step of the N envs
GRADIENT_STEPS = 2


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, timesteps=100_000, n_envs=N_ENVS, eval_every=20_000, prefix="sac-")
    a = p.parse_args()
    check_args(p, a)

    import torch
    from fistd.agents.extractor import TactileCloudExtractor
    from fistd.agents.sb3 import make_sb3_vec_env
    from fistd.agents.training import TrainingRun, stop_on_sigterm
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecMonitor

    torch.set_num_threads(2)
    out = a.out or Path(f"agents/runs/sac-{a.task}-s{a.seed}")
    kw = env_kwargs(a.task, a.touches, a.object, a.variance, a.probabilities)
    venv = VecMonitor(make_sb3_vec_env(a.n_envs, seed=a.seed, **kw))
    hyper = dict(
        buffer_size=BUFFER_SIZE,
        learning_starts=LEARNING_STARTS,
        batch_size=BATCH_SIZE,
        learning_rate=LEARNING_RATE,
        gamma=GAMMA,
        tau=TAU,
        train_freq=TRAIN_FREQ,
        gradient_steps=GRADIENT_STEPS,
    )
    model = SAC(
        "MultiInputPolicy",
        venv,
        policy_kwargs=dict(
            features_extractor_class=TactileCloudExtractor,
            features_extractor_kwargs=dict(point_width=POINT_WIDTH),
            net_arch=NET_ARCH["pi"],
        ),
        seed=a.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=str(a.logdir),
        **hyper,
    )
    meta = {"algo": "SAC", "task": a.task, "seed": a.seed, "hyperparameters": hyper | {"n_envs": a.n_envs}}
    run = TrainingRun(model, out, kw, meta, a.eval_every, eval_episodes=a.eval_episodes)
    stop_on_sigterm()
    try:
        model.learn(
            total_timesteps=a.timesteps,
            callback=run.callback(),
            progress_bar=True,
            tb_log_name=f"sac-{a.task}-s{a.seed}",
        )
    except KeyboardInterrupt:
        print("interrupted: saving and evaluating the policy so far")
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
