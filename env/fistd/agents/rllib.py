"""``fistd/TactileExplore-v0`` for Ray RLlib: an env creator registered with ``register_env``, and
loading a trained RLlib checkpoint as a policy for ``fistd.agents.evaluation``.

RLlib's env runners call the creator with their ``EnvContext`` (the ``env_config`` dict: the
env's keyword arguments plus ``seed``). With ``gym_env_vectorize_mode="vector_entry_point"``
(what :func:`env_runner_settings` sets) the creator is called with ``num_envs`` and returns the
native batch ``TactileExploreVectorEnv`` (all the runner's episodes stepped in one call into
Rust), else one ``TactileExploreEnv``. Either way:

- **Observations are flattened** into one float32 ``Box`` (``gymnasium``'s ``FlattenObservation``:
  the Dict's keys in the space's order, which is sorted, each array row-major), which RLlib's
  default encoders take as they are (an MLP; RLlib has no default encoder for ``Dict`` spaces).
  :func:`flatten_observation` does the same to one observation outside RLlib.
- **Seeds are per env runner and per slot.** RLlib resets an env runner's env once with
  ``seed = config.seed + worker_index``; the creator spreads that over the runner's ``n`` slots as
  ``seed * n + j`` for slot ``j``, so no two slots of any two runners start from the same seed
  (Gymnasium's own vector envs would use ``seed + j``, which overlaps the next runner's) and a run
  with the same seed and number of env runners samples the same episodes. Later episodes of a
  slot draw from that slot's generator; ``config.seed=None`` leaves every slot unseeded.

Nothing here imports ray until a function that needs it is called; a missing ray raises an
ImportError that names ``pip install '.[ray]'``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

#: The name :func:`register` registers the creator under (``config.environment(ENV_NAME, ...)``).
ENV_NAME = "fistd/TactileExplore-rllib"
#: The sidecar an RLlib checkpoint directory holds for ``agents/evaluate.py`` (env arguments).
SIDECAR = "fistd.json"
_MISSING_RAY = "Ray RLlib is not installed; install the extra with: pip install '.[ray]' (or 'fistd[ray]')"


def require_ray():
    """``ray``, or an ImportError saying how to install it."""
    try:
        import ray
        import ray.rllib  # noqa: F401
    except ImportError as e:
        raise ImportError(f"{_MISSING_RAY} ({e})") from e
    return ray


class _SpreadSeed(gym.vector.VectorWrapper):
    """Maps a vector reset's integer seed ``s`` to the slot seeds ``s * n + j`` (see the module
    docstring): the native batch would seed slot ``j`` with ``s + j``, overlapping the runner
    with seed ``s + 1``."""

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, int | np.integer):
            seed = [int(seed) * self.num_envs + j for j in range(self.num_envs)]
        return self.env.reset(seed=seed, options=options)


def env_creator(config: Mapping[str, Any]) -> gym.Env | gym.vector.VectorEnv:
    """The env RLlib's env runners build from ``env_config``: every key but ``num_envs`` (set by
    RLlib in ``vector_entry_point`` mode) and ``seed`` (recorded only; RLlib passes the runner's
    seed to ``reset``) is a ``fistd/TactileExplore-v0`` keyword argument."""
    import fistd  # noqa: F401  (registers the env in this process: env runners are fresh processes)
    from fistd.vector import TactileExploreVectorEnv

    kwargs = {k: v for k, v in dict(config).items() if k not in ("num_envs", "seed")}
    num_envs = dict(config).get("num_envs")
    if num_envs is None:
        return gym.wrappers.FlattenObservation(gym.make("fistd/TactileExplore-v0", **kwargs))
    # The native batch: next-step autoreset, as RLlib's sampling loop expects.
    venv = TactileExploreVectorEnv(int(num_envs), autoreset_mode="next_step", **kwargs)
    return gym.wrappers.vector.FlattenObservation(_SpreadSeed(venv))


def register(name: str = ENV_NAME) -> str:
    """Registers :func:`env_creator` with ``ray.tune.registry.register_env`` under ``name`` (in
    the driver; RLlib ships the registry to its env runners) and returns the name."""
    require_ray()
    from ray.tune.registry import register_env

    register_env(name, env_creator)
    return name


def env_runner_settings(num_env_runners: int, num_envs_per_env_runner: int) -> dict[str, Any]:
    """Keyword arguments of ``AlgorithmConfig.env_runners`` for the native batch: the creator
    returns a vector env itself (``vector_entry_point``), one CPU per env runner."""
    if num_env_runners < 0 or num_envs_per_env_runner < 1:
        raise ValueError(
            f"num_env_runners must be >= 0 and num_envs_per_env_runner >= 1, "
            f"got {num_env_runners} and {num_envs_per_env_runner}"
        )
    return dict(
        num_env_runners=int(num_env_runners),
        num_envs_per_env_runner=int(num_envs_per_env_runner),
        gym_env_vectorize_mode="vector_entry_point",
        num_cpus_per_env_runner=1,
    )


def flatten_observation(obs: Mapping[str, np.ndarray], keys: list[str] | None = None) -> np.ndarray:
    """One Dict observation as the flat float32 vector the RLlib policies read: the arrays of
    ``keys`` concatenated row-major, as ``FlattenObservation`` does. The default is the keys
    sorted, the order of the env's ``Dict`` space (Gymnasium sorts a plain dict's keys), not the
    observation dict's own order."""
    return np.concatenate([np.asarray(obs[k], np.float32).ravel() for k in (keys or sorted(obs))])


def module_dir(checkpoint: str | Path) -> Path:
    """The RLModule inside an ``Algorithm.save_to_path`` checkpoint directory."""
    path = Path(checkpoint) / "learner_group" / "learner" / "rl_module" / "default_policy"
    if not path.is_dir():
        raise FileNotFoundError(
            f"{checkpoint} is not an RLlib algorithm checkpoint (no {path.relative_to(checkpoint)}); "
            "agents/train_rllib.py writes them with --out"
        )
    return path


def load_rllib(checkpoint: str | Path, deterministic: bool = True, seed: int = 0):
    """An RLlib checkpoint (written by ``agents/train_rllib.py``) as a
    ``fistd.agents.evaluation.LoadedPolicy``: the RLModule's inference pass on the flattened
    observation; its action distribution's mode (``deterministic``; PPO's Gaussian mean, SAC's
    squashed mean) or a sample (torch's global generator, seeded with ``seed`` here), clipped to
    the action space as RLlib's env runners do. The env arguments come from the checkpoint's
    ``fistd.json``."""
    require_ray()
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.distribution.torch.torch_distribution import TorchSquashedGaussian
    from ray.rllib.core.rl_module.rl_module import RLModule

    from fistd.agents.evaluation import LoadedPolicy

    checkpoint = Path(checkpoint).resolve()  # RLlib reads relative paths as URIs without a scheme
    module = RLModule.from_checkpoint(str(module_dir(checkpoint)))
    module.eval()
    sidecar = checkpoint / SIDECAR
    meta = json.loads(sidecar.read_text()) if sidecar.is_file() else {}
    keys = meta.get("observation_keys")
    dist_cls = module.get_inference_action_dist_cls()
    size = int(module.observation_space.shape[0])
    torch.manual_seed(seed)

    def act(obs):
        x = flatten_observation(obs, keys)
        if x.shape[0] != size:
            raise ValueError(
                f"the observation flattens to {x.shape[0]} numbers but the checkpoint's policy reads {size}: "
                f"evaluate with the env arguments it was trained with ({meta.get('env_kwargs')})"
            )
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.from_numpy(x)[None]})
            dist = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
            if not deterministic:
                a = dist.sample()
            elif isinstance(dist, TorchSquashedGaussian):
                # SAC's policy: its mode is the tanh-squashed mean (RLlib's to_deterministic()
                # would return the mean before the squash).
                a = dist.low + (torch.tanh(dist.loc) + 1.0) * (dist.high - dist.low) / 2.0
            else:
                a = dist.to_deterministic().sample()
        return np.clip(a[0].numpy().astype(np.float32), -1.0, 1.0)

    name = f"rllib:{checkpoint}" + ("" if deterministic else " (stochastic)")
    return LoadedPolicy(name, act, lambda: None, dict(meta.get("env_kwargs", {})))
