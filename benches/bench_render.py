"""Frame cost of ``render_mode="rgb_array"`` (the Rust software rasteriser): milliseconds per
320 x 240 frame after 24 spread pokes, for three YCB meshes and three option sets.

    python benches/bench_render.py [--frames 100]
"""

from __future__ import annotations

import argparse
import time

import fistd  # noqa: F401
import gymnasium as gym
from fistd.policies import SpreadPokes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=100)
    a = p.parse_args()
    for oid in ["025_mug", "035_power_drill", "003_cracker_box"]:
        env = gym.make("fistd/TactileExplore-v0", object_id=oid, render_mode="rgb_array", max_touches=24)
        obs, _ = env.reset(seed=1)
        policy = SpreadPokes(24, seed=0)
        for _ in range(23):
            obs, *_ = env.step(policy(obs))
        faces = len(fistd.objects.load(oid).faces)
        for name, opts in [
            ("default", {}),
            ("variance", {"show_variance": True}),
            ("concealed", {"show_object": False}),
        ]:
            env.unwrapped.render_options = opts
            env.render()
            t = time.perf_counter()
            for _ in range(a.frames):
                env.render()
            ms = 1e3 * (time.perf_counter() - t) / a.frames
            print(f"{oid} ({faces} faces) {name:10s} {ms:5.2f} ms/frame")


if __name__ == "__main__":
    main()
