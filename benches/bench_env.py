"""Env steps per second: poke mode, random actions, coverage reward, through the Python API
(gym.make with its wrappers, and the bare env) beside the Rust core alone, in one run; with the
variance observation off and on (32- and 256-touch episodes: the GP grows over an episode).

    python benches/bench_env.py            # add --no-rust to skip the cargo bench
    python benches/bench_env.py --world --no-rust   # also the table and movable settings
"""

from __future__ import annotations

import argparse
import os
import subprocess
import time

import fistd
import gymnasium as gym
import numpy as np
from fistd import objects


def python_steps_per_second(env, steps: int, dim: int) -> float:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, dim)).astype(np.float32)
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=50_000)
    p.add_argument("--no-rust", action="store_true")
    p.add_argument("--world", action="store_true", help="also table=True and movable=True (mug, 32 touches)")
    args = p.parse_args()
    print(f"fistd {fistd.__version__}, one process, one thread")
    runs = [
        ("025_mug", "poke", False, 32, {}),
        ("037_scissors", "poke", False, 32, {}),
        ("025_mug", "move", False, 32, {}),
        ("025_mug", "poke", True, 32, {}),
        ("025_mug", "poke", True, 256, {}),
    ]
    if args.world:
        runs += [
            ("025_mug", "poke", False, 32, {"table": True}),
            ("025_mug", "poke", False, 32, {"table": True, "movable": True}),
            ("025_mug", "move", False, 32, {"table": True, "movable": True}),
        ]
    for object_id, mode, variance, touches, world in runs:
        dim = 4 if mode == "poke" else 3
        # the variance field and the physics of a table are the slow parts
        steps = args.steps if not (variance or world) else max(args.steps // 10, 512)
        wrapped = gym.make(
            "fistd/TactileExplore-v0",
            object_id=object_id,
            action_mode=mode,
            observe_variance=variance,
            max_touches=touches,
            **world,
        )
        bare = wrapped.unwrapped
        w = python_steps_per_second(wrapped, steps, dim)
        b = python_steps_per_second(bare, steps, dim)
        label = f"{object_id} {mode} variance={variance} touches={touches}"
        label += "".join(f" {k}={v}" for k, v in world.items())
        print(f"python env steps/s {label}: gym.make {w:.0f}, unwrapped {b:.0f}")
    if not args.no_rust:
        env = dict(os.environ, FISTD_YCB_DIR=str(objects.ycb_dir()))
        out = subprocess.run(
            ["cargo", "bench", "--quiet", "--bench", "env_steps"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        print(out.stdout.strip())


if __name__ == "__main__":
    main()
