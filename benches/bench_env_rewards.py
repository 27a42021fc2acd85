"""Cost of the pipeline rewards per env step: ``reward="recognition"`` (incremental Triangle-Net)
against classifying the whole cloud from scratch after every touch, and the last step of
``reward="grasp"`` (uGPIS or raw contacts, detection, trial).

Run: ``python benches/bench_env_rewards.py [--episodes 5] [--touches 32] [--mode poke|move]``.
"""

import argparse
import time

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
from fistd.policies import SpreadPokes
from fistd.recognition import Recognizer


def episode_times(env, touches: int, seed: int, mode: str, rescore=None) -> tuple[list[float], list[float]]:
    """Per-step wall times (s) of one episode, and of ``rescore(cloud)`` after each step."""
    policy = SpreadPokes(touches, seed=seed)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    steps, extra = [], []
    tangent = rng.normal(size=3)
    for i in range(touches):
        if mode == "poke":
            a = policy(obs)
        else:  # strokes, as the tactile test set's: pushed inwards while sliding sideways
            p = obs["probe"].astype(np.float64)
            inward = -p / max(np.linalg.norm(p), 1e-9)
            if i % 12 == 0:
                tangent = rng.normal(size=3)
            tan = tangent - tangent.dot(inward) * inward
            a = (0.6 * inward + 0.8 * tan / max(np.linalg.norm(tan), 1e-9)).astype(np.float32)
        t = time.perf_counter()
        obs, _, term, trunc, _ = env.step(a)
        steps.append(time.perf_counter() - t)
        c = env.unwrapped.tactile_cloud()
        if rescore is not None and len(c["points"]) >= 3:
            t = time.perf_counter()
            rescore(c["points"], c["normals"])
            extra.append(time.perf_counter() - t)
        if term or trunc:
            break
    return steps, extra


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--touches", type=int, default=32)
    ap.add_argument("--mode", choices=["poke", "move"], default="poke")
    ap.add_argument("--object", default="025_mug")
    a = ap.parse_args()
    kw = dict(object_id=a.object, action_mode=a.mode, observe_variance=False, max_touches=a.touches)

    def med(v):
        return 1e3 * float(np.median(v))

    base = gym.make("fistd/TactileExplore-v0", reward="coverage", **kw)
    t0 = [t for e in range(a.episodes) for t in episode_times(base, a.touches, e, a.mode)[0]]
    rec = gym.make("fistd/TactileExplore-v0", reward="recognition", **kw)
    net = Recognizer.default()
    t1, t_full = [], []
    for e in range(a.episodes):
        s, x = episode_times(rec, a.touches, e, a.mode, rescore=lambda p, n: net.classify(p, n))
        t1 += s
        t_full += x
    print(f"{a.object}, {a.mode}, {a.touches} touches x {a.episodes} episodes; median ms per step")
    print("| reward | env step (ms) | from-scratch classification of the cloud (ms) |")
    print("|---|---|---|")
    print(f"| coverage | {med(t0):.3f} | |")
    extra = med(t1) - med(t0)
    print(f"| recognition | {med(t1):.3f} (+{extra:.3f} for the classifier) | {med(t_full):.3f} |")
    for source, sheet in (("raw", "void"), ("ugpis", "void"), ("ugpis", "both")):
        env = gym.make(
            "fistd/TactileExplore-v0", reward="grasp", grasp_source=source, ugpis_sheet=sheet, **kw
        )
        last = [episode_times(env, a.touches, e, a.mode)[0][-1] for e in range(a.episodes)]
        name = source if source == "raw" else f"{source}, ugpis_sheet={sheet}"
        print(f"| grasp ({name}), last step | {med(last):.1f} | |")


if __name__ == "__main__":
    main()
