"""The posterior verdict as a training reward: at an episode's end, 1 if the classifier and the
registration together (:meth:`fistd.Recognizer.hypotheses`, the rule of ``agents/evaluate.py
--posterior``) name the true object, else 0.

The env's ``"correct"`` term is the classifier's verdict alone; under the posterior rule spread
pokes gain 3-5 points (docs/agents.md), and touches chosen for the registration gain more
(``disambiguate``). An agent trained on the classifier's verdict is not rewarded for those
touches; this wrapper rewards the rule it is then measured by. The verdict reads only the
finished episode's observation (its contacts and normals), as the harness does.

    venv = vec_posterior_reward(make_sb3_vec_env(16, seed=0, max_touches=16), weight=1.0)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["posterior_judge", "vec_posterior_reward"]


def posterior_judge(
    classifier_weights: str | None, probe_radius: float, workspace_radius: float
) -> Callable[[dict[str, np.ndarray], str], float]:
    """``(final obs, true id) -> 1.0 / 0.0``: whether :meth:`fistd.Recognizer.hypotheses` on the
    observed contacts names the true object (0 for a cloud it cannot take: too few points)."""
    from fistd.disambiguate import _support, observed_cloud
    from fistd.recognition import DEFAULT_WEIGHTS

    rec, _ = _support(str(classifier_weights or DEFAULT_WEIGHTS), float(probe_radius))
    radius = float(workspace_radius)

    def judge(obs: dict[str, np.ndarray], object_id: str) -> float:
        try:
            h = rec.hypotheses(*observed_cloud(obs, radius))
        except ValueError:
            return 0.0
        return float(h.best == object_id)

    return judge


def vec_posterior_reward(venv, weight: float = 1.0):
    """The SB3 ``VecEnv`` ``venv`` (support-set objects, ``object_id`` in the infos) with
    ``weight`` × the posterior verdict added to each episode's last reward; the verdict is also
    put in that step's info as ``"correct_posterior"``."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    if not (isinstance(weight, int | float) and np.isfinite(weight) and weight > 0):
        raise ValueError(f"weight must be a positive number, got {weight!r}")
    try:
        kwargs, probe, radius = (
            venv.get_attr(k)[0] for k in ("_init_kwargs", "probe_radius", "workspace_radius")
        )
    except AttributeError as e:
        raise TypeError("vec_posterior_reward wraps a VecEnv of fistd/TactileExplore-v0 envs") from e
    judge = posterior_judge(kwargs.get("classifier_weights"), probe, radius)

    class VecPosteriorReward(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            rewards = np.array(rewards, np.float32, copy=True)
            for i in np.flatnonzero(dones):
                final = infos[i].get("terminal_observation")
                if final is None or "object_id" not in infos[i]:
                    raise RuntimeError(
                        "vec_posterior_reward needs each ended episode's terminal_observation and "
                        "object_id in its info (SB3's VecEnv convention)"
                    )
                verdict = judge(final, infos[i]["object_id"])
                infos[i]["correct_posterior"] = verdict
                rewards[i] += np.float32(weight * verdict)
            return obs, rewards, dones, infos

    return VecPosteriorReward(venv)
