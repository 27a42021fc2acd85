"""Which sheet of the uGPIS shell to plan grasps on: the whole surface (Section III-B), or the sheet
facing the sensed free space (``UGPIS.sample_surface(sheet="void")``, the env's grasp path), beside
the raw contacts, on the same spread-poke episodes.

Per episode (the 24 support-set objects in turn, seeds S, S+1, ...): ``SpreadPokes(T)`` in the env,
then for each cloud the top-ranked Alg. 2 grasp (no centre of mass), checked against the true
object (an open gripper striking it fails) and tried in today's trial, as the env's grasp reward
does. Also, for each uGPIS cloud, the mean cosine between its normals and the true surface's at the
nearest point, and the share pointing against it. ``--distances K ...`` adds point-level variants of
the void test at K lengthscales out along the normal (the choice of one lengthscale).

    python benches/ugpis_sheet.py                        # 16 touches, 96 episodes (~2 min)
    python benches/ugpis_sheet.py --touches 64 --episodes 48
    python benches/ugpis_sheet.py --distances 0.5 1 1.5 2
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import fistd
import gymnasium as gym
import numpy as np
from fistd import grasp as fg
from fistd import objects
from fistd.policies import SpreadPokes
from fistd.recognition import SUPPORT_SET
from scipy.spatial import cKDTree


def outcome(points: np.ndarray, normals: np.ndarray, mesh, pose: np.ndarray) -> str:
    """What the env's grasp reward makes of a cloud: held, dropped, collides, no grasp."""
    if len(points) < 10:
        return "too few points"
    grasps = fg.detect(points, normals)
    if not grasps:
        return "no grasp"
    if fg.collides(mesh, pose, grasps[0]):
        return "collides"
    return "held" if fg.trial(mesh, pose, grasps[0]).success else "dropped"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--touches", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=96)
    ap.add_argument("--seed", type=int, default=2_000_000, help="first episode seed (calibration seeds)")
    ap.add_argument(
        "--distances", type=float, nargs="*", default=[], help="extra void tests, in lengthscales"
    )
    a = ap.parse_args()
    env = gym.make(
        "fistd/TactileExplore-v0",
        objects=list(SUPPORT_SET),
        max_touches=a.touches,
        observe_variance=False,
        reward="coverage",
    )
    tally: dict[str, Counter] = {}
    normal_stats: dict[str, list[tuple[float, float]]] = {}
    t0 = time.perf_counter()
    for i in range(a.episodes):
        obj = SUPPORT_SET[i % len(SUPPORT_SET)]
        obs, info = env.reset(seed=a.seed + i, options={"object_id": obj})
        policy = SpreadPokes(a.touches, seed=a.seed + i)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            done = term or trunc
        cloud = env.unwrapped.tactile_cloud()
        pose = np.asarray(info["object_pose"])
        mesh = objects.load(obj)
        clouds = {"raw": (cloud["points"], cloud["normals"])}
        if len(cloud["points"]):
            model = fistd.UGPIS(cloud["points"], cloud["free"]).fit()
            both = model.sample_surface(16384, sheet="both")
            clouds["uGPIS, both sheets"] = both
            clouds["uGPIS, void sheet"] = model.sample_surface(16384, sheet="void")
            ls = model.hyper["lengthscale"]
            for k in a.distances:
                mean, _ = model.predict(both[0] + k * ls * both[1])
                keep = mean < 0.5 * model.params["u"]
                clouds[f"uGPIS, points {k:g} lengthscales from void"] = (both[0][keep], both[1][keep])
            true_p, true_n = fg.model_cloud(mesh, pose, 16384)
            tree = cKDTree(true_p)
            for name, (p, n) in clouds.items():
                if name != "raw" and len(p):
                    cos = np.sum(n * true_n[tree.query(p)[1]], axis=1)
                    normal_stats.setdefault(name, []).append((float(cos.mean()), float(np.mean(cos < 0))))
        for name, (p, n) in clouds.items():
            tally.setdefault(name, Counter())[outcome(p, n, mesh, pose)] += 1
    env.close()
    wall = time.perf_counter() - t0
    print(f"{a.episodes} episodes, {a.touches} spread pokes, seeds {a.seed}+, {wall:.0f} s")
    for name, c in tally.items():
        held = c["held"] / a.episodes
        half = 1.96 * np.sqrt(held * (1 - held) / a.episodes)
        line = f"{name:44s} held {100 * held:5.1f} ± {100 * half:4.1f} %   " + ", ".join(
            f"{k} {v}" for k, v in c.most_common() if k != "held"
        )
        if name in normal_stats:
            s = np.asarray(normal_stats[name])
            line += f"   normals: mean cos {s[:, 0].mean():.2f}, "
            line += f"against the true {100 * s[:, 1].mean():.0f} %"
        print(line)


if __name__ == "__main__":
    main()
