"""RLlib env steps per second with 1 and 2 env runners (and more with --runners), in one run, beside
the bare env the runners step: how much RLlib's sampling costs and how it scales with runners.

    python benches/bench_rllib.py                       # recognition reward, 1 and 2 runners
    python benches/bench_rllib.py --runners 1 2 --rayon-threads 0 1 --iterations 4

For each number of env runners it builds agents/train_rllib.py's PPO (8 native-batch slots per
runner, 16 touches, the support set, variance off unless --variance) on a local Ray instance and measures
  sampling   the runners sampling in parallel (EnvRunner.sample, --sample-steps per runner, timed in
             the driver): env steps/s summed over the runners;
  training   whole PPO iterations (sample --batch env steps, then 4 epochs of updates in the driver);
  per CPU    env steps per CPU-second of each runner process while it samples: the rate on a core of
             its own, robust to other load on the machine.
"bare" is the same env (env_creator, 8 slots, flattened) stepped with random actions in one process.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "agents"))


def bare_rate(kw: dict, slots: int, seconds: float) -> float:
    from fistd.agents.rllib import env_creator

    venv = env_creator(dict(kw, num_envs=slots))
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (64, slots, 4)).astype(np.float32)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(actions[n % 64])
        n += 1
    return n * slots / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runners", nargs="+", type=int, default=[1, 2])
    p.add_argument("--reward", default="recognition", help="a train_ppo.py task")
    p.add_argument("--envs-per-runner", type=int, default=8)
    p.add_argument("--sample-steps", type=int, default=4096, help="env steps per runner per round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--iterations", type=int, default=3, help="PPO iterations timed (after one warm-up)")
    p.add_argument("--batch", type=int, default=2048)
    p.add_argument("--variance", action="store_true", help="observe the variance grid")
    p.add_argument(
        "--rayon-threads",
        nargs="+",
        type=int,
        default=[1],
        help="RAYON_NUM_THREADS in the env runners, one Ray instance each (0: unset, all cores)",
    )
    a = p.parse_args()

    import ray
    import torch
    import train_rllib
    from train_ppo import env_kwargs

    torch.set_num_threads(1)  # the learner in the driver, as agents/train_rllib.py runs it

    kw = env_kwargs(a.reward, 16, None, a.variance)
    if a.rayon_threads[0]:
        # The bare env with the runners' pool size (read when the pool starts, at the first step).
        os.environ["RAYON_NUM_THREADS"] = str(a.rayon_threads[0])
    print(
        f"bare env, {a.envs_per_runner} slots, one process, "
        f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}: "
        f"{bare_rate(kw, a.envs_per_runner, 4):.0f} /s"
    )
    for threads in a.rayon_threads:
        ray.init(
            num_cpus=max(2, max(a.runners)),
            object_store_memory=300 << 20,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"RAYON_NUM_THREADS": str(threads)} if threads else {}},
        )
        try:
            for n in a.runners:
                config = train_rllib.build_config("ppo", kw, 0, n, a.envs_per_runner, a.batch)
                train, rates, per_cpu = measure(config, a)
                print(
                    f"RAYON_NUM_THREADS={threads or 'unset'}, {n} env runner(s) x {a.envs_per_runner} slots: "
                    f"PPO iterations {train:.0f} env steps/s; "
                    f"sampling {' / '.join(f'{r:.0f}' for r in rates)} env steps/s; per CPU-second of a "
                    f"runner {min(per_cpu):.0f}-{max(per_cpu):.0f}",
                    flush=True,
                )
        finally:
            ray.shutdown()


def measure(config, a) -> tuple[float, list[float]]:
    """Env steps/s of whole PPO iterations, then of the env runners sampling on their own."""
    algo = config.build_algo()
    try:
        local = config.num_env_runners == 0
        algo.train()  # warm-up
        t0 = time.perf_counter()
        for _ in range(a.iterations):
            algo.train()
        train = a.iterations * a.batch / (time.perf_counter() - t0)
        rates, per_cpu = [], []
        for _ in range(a.rounds):
            t0 = time.perf_counter()
            got = algo.env_runner_group.foreach_env_runner(
                lambda r, k=a.sample_steps: _sample_timed(r, k), local_env_runner=local
            )
            rates.append(sum(steps for steps, _ in got) / (time.perf_counter() - t0))
            per_cpu += [steps / cpu for steps, cpu in got]
    finally:
        algo.stop()
    return train, rates, per_cpu


def _sample_timed(runner, k: int) -> tuple[int, float]:
    """Env steps one runner samples and the CPU seconds its process spent on them (all threads):
    what a core of its own would give, whatever else shares the machine."""
    c0 = time.process_time()
    steps = sum(len(e) for e in runner.sample(num_timesteps=k))
    return steps, time.process_time() - c0


if __name__ == "__main__":
    main()
