"""Train a PPO agent (stable-baselines3) to poke where coverage grows fastest, and compare it with
the scripted spread-out pokes and random pokes on held-out seeds.

    python agents/train_ppo.py --timesteps 50000

Hyper-parameters are at the top; the run can be interrupted (Ctrl-C) and still evaluates.
"""

from __future__ import annotations

import argparse

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
from fistd.policies import RandomPokes, SpreadPokes

OBJECT_ID = "025_mug"
MAX_TOUCHES = 16
N_MAX = 64
N_ENVS = 4
N_STEPS = 256
BATCH_SIZE = 256
LEARNING_RATE = 3e-4
GAMMA = 0.99
EVAL_EPISODES = 20


def evaluate(policy, env, episodes: int, seed0: int = 10_000) -> float:
    cover = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed0 + ep)
        if hasattr(policy, "reset"):
            policy.reset()
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            done = term or trunc
        cover.append(info["coverage"])
    return float(np.mean(cover))


def main() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    p = argparse.ArgumentParser()
    p.add_argument("--timesteps", type=int, default=50_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    kw = dict(object_id=OBJECT_ID, max_touches=MAX_TOUCHES, n_max=N_MAX)
    venv = make_vec_env("fistd/TactileExplore-v0", n_envs=N_ENVS, seed=args.seed, env_kwargs=kw)
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=N_STEPS,
        batch_size=BATCH_SIZE,
        learning_rate=LEARNING_RATE,
        gamma=GAMMA,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    try:
        model.learn(total_timesteps=args.timesteps, progress_bar=True)
    except KeyboardInterrupt:
        print("interrupted; evaluating the policy so far")
    env = gym.make("fistd/TactileExplore-v0", **kw)
    ppo = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
    for name, pol in [
        ("ppo", ppo),
        ("spread pokes", SpreadPokes(MAX_TOUCHES, seed=0)),
        ("random pokes", RandomPokes(seed=0)),
    ]:
        print(
            f"{name:14s} mean coverage after {MAX_TOUCHES} touches: {evaluate(pol, env, EVAL_EPISODES):.1%}"
        )


if __name__ == "__main__":
    main()
