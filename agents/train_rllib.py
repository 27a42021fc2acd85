"""Train a PPO or SAC agent with Ray RLlib on the FIST-D rewards, on one machine or a Ray cluster.

    python agents/train_rllib.py --algo ppo --reward recognition --iterations 100 --num-env-runners 2
    python agents/train_rllib.py --algo ppo --encoder set --iterations 100 --num-env-runners 2
    python agents/train_rllib.py --algo sac --reward grasp --iterations 200 --out agents/runs/rllib-sac
    ray start --head   # (on the head node; `ray start --address HEAD:6379` on the others)
    python agents/train_rllib.py --address auto --num-env-runners 32 --iterations 500

The rewards are agents/train_ppo.py's tasks (recognition = {"recognition": 1, "correct": 1} on the
24 support-set objects, grasp = {"grasp": 1} on raw contacts, ...; 16 touches). Each of the
--num-env-runners env runners (a Ray actor, one CPU) steps --envs-per-runner episodes in one
native batch (fistd.agents.rllib); with 0 the driver samples itself. The policy is RLlib's default
MLP on the flattened observation, or for PPO with --encoder set the SB3 agents' set encoder
(fistd.agents.rllib_set). Every iteration samples and trains (PPO: --batch env steps,
then 4 epochs; SAC: at least 100 env steps, one update of 256 replayed transitions per batch step
of the runners' slots) and prints one line. At the end, or at Ctrl-C, the
algorithm is saved to --out (a directory) with fistd.json beside it, which
`python agents/evaluate.py --policy rllib:<out>` evaluates like the SB3 agents.
Needs the extra: pip install '.[ray]'.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from train_ppo import (
    CLIP_RANGE,
    GAE_LAMBDA,
    GAMMA,
    LEARNING_RATE,
    PLAIN_TASKS,
    POINT_WIDTH,
    TOUCHES,
    env_kwargs,
)

# -- hyper-parameters -------------------------------------------------------------------------------
# The MLP on the flattened observation: 128 x 128, then a linear head; PPO's actor and critic
# separate, as in train_ppo.py.
MODEL = dict(fcnet_hiddens=[128, 128], head_fcnet_hiddens=[], vf_share_layers=False)
ENVS_PER_RUNNER = 8  # episodes one env runner steps in one native batch
PPO_BATCH = 1024  # env steps per PPO update (train_ppo.py: 16 envs x 64)
PPO_MINIBATCH = 256
PPO_EPOCHS = 4
SAC_BATCH = 256  # transitions per SAC gradient step
SAC_BUFFER = 200_000
SAC_LEARNING_STARTS = 2_000
SAC_TAU = 0.005
LOSSES = ("total_loss",)


def build_config(
    algo: str,
    kw: dict,
    seed: int = 0,
    num_env_runners: int = 1,
    envs_per_runner: int = ENVS_PER_RUNNER,
    batch: int = PPO_BATCH,
    learning_starts: int = SAC_LEARNING_STARTS,
    num_learners: int = 0,
    encoder: str = "mlp",
    entropy_coeff: float = 0.0,
):
    """The RLlib ``AlgorithmConfig`` of a run (new API stack: RLModule, Learner, EnvRunner) with
    the env arguments ``kw``; ``batch`` is PPO's, ``learning_starts`` SAC's; ``num_learners`` > 0
    trains data-parallel on that many learner actors (one CPU, or GPU, each) instead of the driver;
    ``encoder="set"`` gives PPO the SB3 agents' set encoder (fistd.agents.rllib_set) for the MLP;
    ``entropy_coeff`` weights PPO's entropy bonus (0: none, as SB3's PPO default)."""
    from fistd.agents.rllib import ENV_NAME, env_runner_settings, register
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    register()
    if algo == "ppo":
        from ray.rllib.algorithms.ppo import PPOConfig

        config = PPOConfig().training(
            train_batch_size_per_learner=batch,
            minibatch_size=min(PPO_MINIBATCH, batch),
            num_epochs=PPO_EPOCHS,
            lr=LEARNING_RATE,
            gamma=GAMMA,
            lambda_=GAE_LAMBDA,
            clip_param=CLIP_RANGE,
            entropy_coeff=entropy_coeff,
        )
    else:
        from ray.rllib.algorithms.sac import SACConfig

        config = SACConfig().training(
            train_batch_size_per_learner=SAC_BATCH,
            replay_buffer_config={"type": "EpisodeReplayBuffer", "capacity": SAC_BUFFER},
            num_steps_sampled_before_learning_starts=learning_starts,
            actor_lr=LEARNING_RATE,
            critic_lr=LEARNING_RATE,
            alpha_lr=LEARNING_RATE,
            gamma=GAMMA,
            tau=SAC_TAU,
        )
    if encoder == "set":
        if algo != "ppo":
            raise ValueError(
                "the set encoder is PPO's only (SAC needs Q networks on it too); use --encoder mlp"
            )
        import fistd  # noqa: F401
        import gymnasium as gym
        from fistd.agents.rllib_set import TactileSetPPOModule, layout
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        env = gym.make("fistd/TactileExplore-v0", **kw)
        spec = dict(
            layout=layout(env.observation_space), point_width=POINT_WIDTH, hidden=MODEL["fcnet_hiddens"]
        )
        env.close()
        config = config.rl_module(
            rl_module_spec=RLModuleSpec(module_class=TactileSetPPOModule, model_config=spec)
        )
    else:
        config = config.rl_module(model_config=DefaultModelConfig(**MODEL))
    return (
        config.environment(ENV_NAME, env_config=dict(kw, seed=seed))
        .env_runners(**env_runner_settings(num_env_runners, envs_per_runner))
        .learners(num_learners=num_learners)  # 0: one learner in the driver
        .debugging(seed=seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=100)
    )


def hyperparameters(a: argparse.Namespace) -> dict:
    """What the sidecar records of the run's learning settings."""
    common = dict(lr=LEARNING_RATE, gamma=GAMMA, model=MODEL, encoder=a.encoder, seed=a.seed)
    if a.algo == "ppo":
        ppo = dict(batch=a.batch, minibatch=min(PPO_MINIBATCH, a.batch), epochs=PPO_EPOCHS)
        return common | ppo | dict(gae_lambda=GAE_LAMBDA, clip=CLIP_RANGE, entropy_coeff=a.entropy_coeff)
    return common | dict(batch=SAC_BATCH, buffer=SAC_BUFFER, learning_starts=a.learning_starts, tau=SAC_TAU)


def save(algo, out: Path, a: argparse.Namespace, kw: dict, steps: int, wall: float) -> None:
    """The checkpoint directory and its ``fistd.json`` (what agents/evaluate.py needs)."""
    import fistd  # noqa: F401
    import gymnasium as gym

    out = out.resolve()
    algo.save_to_path(str(out))
    env = gym.make("fistd/TactileExplore-v0", **kw)
    keys = list(env.observation_space.spaces)
    env.close()
    meta = {
        "algo": f"rllib-{a.algo.upper()}",
        "task": a.reward,
        "seed": a.seed,
        "env_kwargs": {k: v for k, v in kw.items() if k != "objects"},
        "objects": list(kw["objects"]),
        "observation_keys": keys,
        "timesteps": steps,
        "iterations": a.iterations,
        "num_env_runners": a.num_env_runners,
        "envs_per_runner": a.envs_per_runner,
        "hyperparameters": hyperparameters(a),
        "wall_seconds": round(wall, 1),
    }
    (out / "fistd.json").write_text(json.dumps(meta, indent=2))
    print(f"saved {out} ({steps} env steps, {wall:.0f} s)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    p.add_argument(
        "--encoder",
        choices=["mlp", "set"],
        default="mlp",
        help="PPO: RLlib's MLP, or the SB3 agents' set encoder",
    )
    p.add_argument("--reward", choices=PLAIN_TASKS, default="recognition", help="train_ppo.py's tasks")
    p.add_argument("--num-env-runners", type=int, default=1, help="Ray actors sampling (0: the driver)")
    p.add_argument("--envs-per-runner", type=int, default=ENVS_PER_RUNNER)
    p.add_argument("--num-learners", type=int, default=0, help="learner actors (0: learn in the driver)")
    p.add_argument("--iterations", type=int, default=10, help="training iterations (sample + update)")
    p.add_argument("--batch", type=int, default=PPO_BATCH, help="PPO: env steps per iteration")
    p.add_argument(
        "--entropy-coeff", type=float, default=0.0, help="PPO: weight of the entropy bonus (default 0)"
    )
    p.add_argument("--learning-starts", type=int, default=SAC_LEARNING_STARTS, help="SAC: steps first")
    p.add_argument("--address", default=None, help="join this Ray cluster ('auto', HOST:PORT); default local")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default all)")
    p.add_argument(
        "--rayon-threads", type=int, default=1, help="threads of each env runner's Rust pool (0: all cores)"
    )
    p.add_argument(
        "--torch-threads", type=int, default=1, help="torch threads of the learner in the driver (default 1)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--touches", type=int, default=TOUCHES)
    p.add_argument("--object", default=None, help="train on one object instead of the support set")
    p.add_argument("--variance", action="store_true", help="observe the variance grid (slower steps)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="checkpoint dir (default agents/runs/rllib-<algo>-<reward>-s<seed>)",
    )
    a = p.parse_args(argv)
    if (
        min(a.iterations, a.envs_per_runner, a.batch, a.touches, a.torch_threads) < 1
        or min(a.num_env_runners, a.num_learners, a.rayon_threads) < 0
    ):
        p.error(
            "--iterations, --envs-per-runner, --batch, --touches and --torch-threads must be positive; "
            "--num-env-runners, --num-learners and --rayon-threads >= 0"
        )
    if not (a.entropy_coeff >= 0 and math.isfinite(a.entropy_coeff)):
        p.error(f"--entropy-coeff must be a finite number >= 0, got {a.entropy_coeff}")
    if a.encoder == "set" and a.algo != "ppo":
        p.error("--encoder set is for --algo ppo (SAC would need its Q networks on the set encoder too)")
    from fistd.agents.training import stop_on_sigterm

    try:
        from fistd.agents.rllib import require_ray

        ray = require_ray()
    except ImportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    out = a.out or Path(f"agents/runs/rllib-{a.algo}-{a.reward}-s{a.seed}")
    kw = env_kwargs(a.reward, a.touches, a.object, a.variance)
    # A local instance by default (object store kept small: a batch is ~2 MB, see docs/agents.md);
    # one already running in this process (a test's) is used as it is, and left running.
    started = not ray.is_initialized()
    if started:
        where = (
            dict(address=a.address) if a.address else dict(num_cpus=a.num_cpus, object_store_memory=300 << 20)
        )
        # Each env runner has one CPU: its Rust thread pool gets as many threads (more spin against
        # the other runners' on the same node; measured in docs/agents.md).
        threads = {"RAYON_NUM_THREADS": str(a.rayon_threads)} if a.rayon_threads else {}
        ray.init(**where, runtime_env={"env_vars": threads}, include_dashboard=False, log_to_driver=False)
    import torch

    # The learner shares the node with the env runners: on 2 busy cores, 2 torch threads made an
    # update 16x slower than 1 (spinning), measured with a 128x128 MLP at batch 256.
    torch.set_num_threads(a.torch_threads)
    algo = None
    t0, steps = time.perf_counter(), 0
    stop_on_sigterm()
    try:
        config = build_config(
            a.algo,
            kw,
            a.seed,
            a.num_env_runners,
            a.envs_per_runner,
            batch=a.batch,
            learning_starts=a.learning_starts,
            num_learners=a.num_learners,
            encoder=a.encoder,
            entropy_coeff=a.entropy_coeff,
        )
        algo = config.build_algo()
        try:
            for i in range(1, a.iterations + 1):
                t = time.perf_counter()
                r = algo.train()
                dt = time.perf_counter() - t
                runners = r.get("env_runners", {})
                new = int(runners.get("num_env_steps_sampled", 0))
                steps = int(r.get("num_env_steps_sampled_lifetime", steps + new))
                # The learner's total loss; none before SAC's first update.
                learned = r.get("learners", {}).get("default_policy", {})
                loss = next((f"{k} {learned[k]:.4g}" for k in LOSSES if k in learned), "no update yet")
                print(
                    f"iter {i}/{a.iterations}: {new} env steps sampled ({steps} total), {dt:.1f} s, "
                    f"{new / dt:.0f} env steps/s; {loss}; "
                    f"episode return {runners.get('episode_return_mean', float('nan')):.3f} "
                    f"({runners.get('num_episodes', 0)} episodes)",
                    flush=True,
                )
        except KeyboardInterrupt:
            print("interrupted: saving the policy so far")
        save(algo, out, a, kw, steps, time.perf_counter() - t0)
    finally:
        # Leave no Ray actors behind, whatever happened.
        if algo is not None:
            algo.stop()
        if started:
            ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
