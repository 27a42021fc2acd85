"""Vectorised stepping: env steps per second of the native batched env beside Gymnasium's and SB3's
own vectorisers and one env alone, variance observation off and on, in one run.

    python benches/bench_vector.py                 # N = 8 envs, 32-touch episodes
    python benches/bench_vector.py --envs 4 --seconds 5
    python benches/bench_vector.py --sweep 2 8 --grid 8   # variance grids of 8³ cells
    python benches/bench_vector.py --paired 8 --rounds 10  # one env and N = 8 native, alternated
    python benches/bench_vector.py --interleaved 8         # the same in 0.25 s turns, 5 repeats
    python benches/bench_vector.py --interleaved 8 --variance-off

Random poke actions, coverage reward, the mug; every vectoriser autoresets. "native" is
TactileExploreVectorEnv (gym.make_vec), "native SB3" its SB3 VecEnv adapter; SubprocVecEnv and
AsyncVectorEnv use the fork start method (safe since the per-process thread pool).
"""

from __future__ import annotations

import argparse
import os
import time

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np

KW = dict(object_id="025_mug", max_touches=32)


def rate_vector(venv, n: int, seconds: float) -> float:
    """Env steps/s of a Gymnasium vector env or an SB3 VecEnv (both take ``step(actions)``)."""
    rng = np.random.default_rng(0)
    if isinstance(venv, gym.vector.VectorEnv):
        venv.reset(seed=0)
    else:
        venv.reset()  # SB3: seeded through venv.seed
    actions = rng.uniform(-1, 1, (64, n, 4)).astype(np.float32)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(actions[steps % 64])
        steps += 1
    return steps * n / (time.perf_counter() - t0)


def rate_single(seconds: float, **kw) -> float:
    env = gym.make("fistd/TactileExplore-v0", **kw)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    actions = rng.uniform(-1, 1, (64, 4)).astype(np.float32)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(actions[steps % 64])
        if term or trunc:
            env.reset()
        steps += 1
    return steps / (time.perf_counter() - t0)


def paired(n: int, rounds: int, seconds: float, grid: int) -> None:
    """One env and the native batch of ``n``, variance on, measured back to back ``rounds`` times."""
    kw = dict(KW, observe_variance=True, variance_grid=grid)
    venv = gym.make_vec("fistd/TactileExplore-v0", n, **kw)
    ratios = []
    for r in range(rounds):
        one = rate_single(seconds, **kw)
        nat = rate_vector(venv, n, seconds)
        ratios.append(nat / one)
        print(f"round {r + 1:2d}: one env {one:6.0f} /s, native N={n} {nat:6.0f} /s: {nat / one:.2f}x")
    q = np.quantile(ratios, [0.0, 0.5, 1.0])
    met = sum(x >= 1.8 for x in ratios)
    print(f"ratio over {rounds} rounds: min {q[0]:.2f}x, median {q[1]:.2f}x, max {q[2]:.2f}x", end="; ")
    print(f">= 1.8x in {met}")


def interleaved(n: int, repeats: int, turns: int, turn: float, grid: int, variance: bool = True) -> None:
    """One env and the native batch of ``n`` (variance on unless ``variance`` is false) take
    ``turns`` turns of ``turn`` seconds each, alternately, in one process; each keeps stepping its
    own episodes from turn to turn. The ratio is of the summed rates, so a slow second of a shared
    VM falls on both sides about equally; ``repeats`` such measurements give its spread."""
    kw = dict(KW, observe_variance=variance, variance_grid=grid)
    rng = np.random.default_rng(0)
    one_actions = rng.uniform(-1, 1, (64, 4)).astype(np.float32)
    batch_actions = rng.uniform(-1, 1, (64, n, 4)).astype(np.float32)
    ratios = []
    for r in range(repeats):
        env = gym.make("fistd/TactileExplore-v0", **kw)
        venv = gym.make_vec("fistd/TactileExplore-v0", n, **kw)
        env.reset(seed=r)
        venv.reset(seed=r)
        k1 = kn = 0
        s1 = sn = 0
        t1 = tn = 0.0
        for _ in range(turns):
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < turn:
                _, _, term, trunc, _ = env.step(one_actions[k1 % 64])
                k1 += 1
                s1 += 1
                if term or trunc:
                    env.reset()
            t1 += time.perf_counter() - t0
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < turn:
                venv.step(batch_actions[kn % 64])
                kn += 1
                sn += n
            tn += time.perf_counter() - t0
        one, nat = s1 / t1, sn / tn
        ratios.append(nat / one)
        print(f"repeat {r + 1}: one env {one:6.0f} /s, native N={n} {nat:6.0f} /s: {nat / one:.2f}x")
        env.close()
        venv.close()
    q = np.quantile(ratios, [0.0, 0.5, 1.0])
    print(
        f"ratio over {repeats} repeats of {turns} x {turn} s turns: min {q[0]:.2f}x, median {q[1]:.2f}x, "
        f"max {q[2]:.2f}x"
    )


def main() -> None:
    from fistd.agents.sb3 import make_sb3_vec_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--seconds", type=float, default=4.0, help="per measurement")
    p.add_argument(
        "--sweep",
        nargs="+",
        type=int,
        default=None,
        help="instead: variance on, native and SyncVectorEnv at each of these N against one env",
    )
    p.add_argument(
        "--grid",
        type=int,
        default=16,
        help="cells per axis of the variance grid in --sweep (the env's variance_grid, default 16): the "
        "per-env cache is n x grid^3 floats",
    )
    p.add_argument(
        "--paired",
        type=int,
        default=None,
        metavar="N",
        help="instead: variance on, one env and the native batch of N alternated for --rounds rounds; "
        "each round's ratio is taken from back-to-back measurements, so a slow minute of a shared "
        "machine slows both sides of it",
    )
    p.add_argument("--rounds", type=int, default=10, help="rounds of --paired")
    p.add_argument(
        "--interleaved",
        type=int,
        default=None,
        metavar="N",
        help="instead: one env and the native batch of N in alternating 0.25 s turns (40 each), "
        "--repeats times; the steadiest ratio on a VM whose speed drifts",
    )
    p.add_argument("--repeats", type=int, default=5, help="repeats of --interleaved")
    p.add_argument(
        "--variance-off", action="store_true", help="--interleaved with the variance observation off"
    )
    a = p.parse_args()
    if a.interleaved:
        interleaved(a.interleaved, a.repeats, 40, 0.25, a.grid, variance=not a.variance_off)
        return
    if a.paired:
        paired(a.paired, a.rounds, a.seconds, a.grid)
        return
    if a.sweep:
        kw = dict(KW, observe_variance=True, variance_grid=a.grid)
        one = rate_single(a.seconds, **kw)
        print(f"one env, variance on ({a.grid}^3 cells): {one:.0f} /s")
        for n in a.sweep:
            nat = rate_vector(gym.make_vec("fistd/TactileExplore-v0", n, **kw), n, a.seconds)
            sync = gym.vector.SyncVectorEnv([lambda kw=kw: gym.make("fistd/TactileExplore-v0", **kw)] * n)
            syn = rate_vector(sync, n, a.seconds)
            print(
                f"N={n:3d}: native {nat:6.0f} /s ({nat / one:.2f}x)   "
                f"SyncVectorEnv {syn:6.0f} /s ({syn / one:.2f}x)"
            )
        return
    n, s = a.envs, a.seconds
    print(
        f"fistd {fistd.__version__}: {n} envs, {os.cpu_count()} cores, {s:.0f} s per measurement; env steps/s"
    )
    for variance in (False, True):
        kw = dict(KW, observe_variance=variance)
        one = rate_single(s, **kw)
        rows = [("one env (gym.make)", one)]
        rows.append(
            ("native (gym.make_vec)", rate_vector(gym.make_vec("fistd/TactileExplore-v0", n, **kw), n, s))
        )
        rows.append(("native SB3 adapter", rate_vector(make_sb3_vec_env(n, seed=0, **kw), n, s)))
        dummy = make_vec_env(
            "fistd/TactileExplore-v0", n_envs=n, seed=0, env_kwargs=kw, vec_env_cls=DummyVecEnv
        )
        rows.append(("SB3 DummyVecEnv", rate_vector(dummy, n, s)))
        sub = make_vec_env(
            "fistd/TactileExplore-v0",
            n_envs=n,
            seed=0,
            env_kwargs=kw,
            vec_env_cls=SubprocVecEnv,
            vec_env_kwargs=dict(start_method="fork"),
        )
        rows.append(("SB3 SubprocVecEnv (fork)", rate_vector(sub, n, s)))
        sub.close()
        asy = gym.vector.AsyncVectorEnv(
            [lambda kw=kw: gym.make("fistd/TactileExplore-v0", **kw)] * n, context="fork"
        )
        rows.append(("gymnasium AsyncVectorEnv (fork)", rate_vector(asy, n, s)))
        asy.close()
        sync = gym.vector.SyncVectorEnv([lambda kw=kw: gym.make("fistd/TactileExplore-v0", **kw)] * n)
        rows.append(("gymnasium SyncVectorEnv", rate_vector(sync, n, s)))
        # A fresh process's first env steps faster than the same env after other envs have run in
        # the process (docs/PERFORMANCE.md), so one env is measured again last: both ratios.
        again = rate_single(s, **kw)
        print(f"-- variance observation {'on' if variance else 'off'}")
        for name, r in rows:
            print(
                f"{name:34s} {r:9.0f} /s   {r / one:5.2f}x one env   {r / again:5.2f}x one env measured last"
            )
        print(f"{'one env (gym.make), measured last':34s} {again:9.0f} /s")


if __name__ == "__main__":
    main()
