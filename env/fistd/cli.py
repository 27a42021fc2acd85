"""The ``fistd`` command: the object library, a scripted demo, and the paper's experiments.

Every subcommand has ``--help``. Errors are one line on stderr with exit status 2; a subcommand
that needs an optional extra says which one to install."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fistd.policies import POLICIES
from fistd.text import plain


def _objects(args: argparse.Namespace) -> int:
    from fistd import objects

    rows = objects.catalog()
    print(f"{len(rows)} YCB objects in {objects.ycb_dir()}")
    print(f"{'id':28s} {'mass (kg)':>10s}  source")
    for object_id, mass, published in rows:
        print(f"{object_id:28s} {mass:10.4f}  {'published' if published else 'estimated'}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    import gymnasium as gym
    from tqdm import tqdm

    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import step_policy

    suffix = args.save.suffix.lower() if args.save is not None else None
    save = args.save if suffix in (".png", ".gif", ".mp4") else None  # a picture
    export = args.save if suffix in (".glb", ".ply") else None  # the episode in 3-D
    if args.save is not None and save is None and export is None:
        raise ValueError(
            f"--save takes a .png (last frame), .gif or .mp4 (every touch), .glb (the 3-D scene) or "
            f".ply (the cloud) path, got {args.save}"
        )
    from fistd.agents.evaluation import load_policy
    from fistd.recognition.recognizer import SUPPORT_SET

    # The harness's loader: a scripted policy, or a checkpoint with the env arguments it was
    # trained with and the wrapper it acts through.
    # without --pokes a trained policy keeps its own budget (a planner student's spread schedule
    # is laid out for it); a scripted one gets the demo's
    scripted = args.policy in POLICIES
    loaded = load_policy(
        args.policy, getattr(args, "pokes", None) or (DEMO_POKES if scripted else None), args.seed
    )
    loaded.reset()
    pokes = getattr(args, "pokes", None) or int(loaded.env_kwargs.get("max_touches", DEMO_POKES))
    policy_kwargs = {k: v for k, v in loaded.env_kwargs.items() if k in POLICY_ENV_KWARGS}
    mode = policy_kwargs.pop("action_mode", None) or getattr(loaded.act, "action_mode", None)
    env = gym.make(
        "fistd/TactileExplore-v0",
        object_id=args.object,
        max_touches=pokes,
        action_mode="move" if mode == "move" else "poke",  # a mixed policy steps with step_as
        table=args.table or args.movable,
        movable=args.movable,
        # a support-set object: the classifier's verdict is reported too (weight 0: no reward)
        reward={"coverage": 1.0, "recognition": 0.0} if args.object in SUPPORT_SET else "coverage",
        render_mode="rgb_array" if save is not None else None,
        render_options={"orbit_per_touch": 0.08}
        if save is not None and save.suffix.lower() != ".png"
        else None,
        **policy_kwargs,
    ).unwrapped
    if loaded.bind is not None:  # a policy that needs the env's radii
        loaded.bind(env)
    stepper = loaded.wrap(env) if loaded.wrap is not None else env
    obs, info = stepper.reset(seed=args.seed)
    pose = info["object_pose"]
    print(
        f"object {info['object_id']} at x,y,z = {np.round(pose[:3], 4)} m, "
        f"quaternion (x,y,z,w) = {np.round(pose[3:], 3)}"
    )
    print(
        f"workspace radius {env.workspace_radius:.3f} m, probe radius 5 mm, {pokes} touches of "
        f"the {args.policy} policy"
    )
    if "table_height" in info:
        movable = ", movable" if args.movable else ""
        print(f"resting on a table at z = {info['table_height']:.4f} m{movable}")
    t0 = time.perf_counter()
    total = 0.0
    touched = 0
    frames = []
    for _ in tqdm(range(pokes), desc="touching", unit="touch", disable=args.quiet):
        before = info["n_contacts"]
        obs, reward, terminated, truncated, info = step_policy(stepper, loaded.act, obs)
        total += reward
        touched += info["n_contacts"] > before
        if save is not None and save.suffix.lower() != ".png":
            frames.append(env.render())
        if terminated or truncated:
            break
    dt = time.perf_counter() - t0
    if save is not None:
        from fistd.images import save_frames

        save_frames(save, frames or [env.render()], fps=4)
        print(f"wrote {save}")
    if export is not None:
        from fistd.export import save_episode

        save_episode(export, env, surface=True)
        print(f"wrote {export}")
    cloud = env.tactile_cloud()
    pts = cloud["points"]
    print(
        f"{touched} of {pokes} touches met the object; "
        f"{len(pts)} contacts, {len(cloud['free'])} free-space points"
    )
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        print(f"contacts span {np.round(lo, 3)} .. {np.round(hi, 3)} m (world)")
    print(
        f"coverage reached: {info['coverage']:.1%} of the surface within 1 cm of a contact "
        f"(summed reward {total:.4f})"
    )
    if "top5" in info:
        guess, p = info["top5"][0]
        if info["correct"]:
            verdict = "right"
        elif guess == info["object_id"]:  # the env counts only a strict maximum as right
            verdict = "tied with another class, so not counted right"
        else:
            verdict = f"wrong; p({info['object_id']}) = {info['confidence']:.3f}"
        print(f"the classifier's top guess: {guess} (p = {p:.3f}), {verdict}")
    if args.movable:
        print(f"the object's centre moved {1000 * info['object_displacement']:.1f} mm")
    print(f"{pokes / dt:.0f} touches/s")
    return 0


#: Touches of a demo when ``--pokes`` is not given (a trained policy: its training budget).
DEMO_POKES = 30
#: The env arguments a policy's observations and actions depend on (a checkpoint's sidecar, or
#: what a scripted policy needs); the demo builds its env with them.
POLICY_ENV_KWARGS = (
    "n_max",
    "observe_variance",
    "variance_grid",
    "observe_probabilities",
    "action_mode",
)


def _is_trained(policy: str) -> bool:
    return policy.startswith("trained:") or policy.endswith((".zip", ".pt"))


def _demo_policy(text: str) -> str:
    """An argparse type: a scripted policy's name, ``trained:<name>`` or a checkpoint ``.zip`` / ``.pt``."""
    if text in POLICIES or _is_trained(text):
        return text
    raise argparse.ArgumentTypeError(
        f"unknown policy {text!r}; valid: {', '.join(POLICIES)}, trained:<name> (a shipped "
        "checkpoint, agents/checkpoints) or a checkpoint's .zip (SB3) or .pt (a planner student) path"
    )


#: Optional packages and the extra that installs each (pyproject.toml).
EXTRAS = {
    "torch": "train",
    "stable_baselines3": "train",
    "sb3_contrib": "train",
    "matplotlib": "train",
    "tensorboard": "train",
    "trimesh": "test",
    "sklearn": "test",
    "skimage": "test",
    "gpytorch": "test",
    "safetensors": "test",
    "moviepy": "test",
    "imageio": "test",
    "playwright": "test",
}


def _missing_extra(command: str, e: ModuleNotFoundError) -> int | None:
    name = (e.name or "").split(".")[0]
    if name in EXTRAS:
        print(f"fistd {command} needs {name}: pip install 'fistd[{EXTRAS[name]}]'", file=sys.stderr)
        return 2
    return None


def _delegate(command: str, module: str, rest: list[str]) -> int:
    import importlib

    try:
        return importlib.import_module(module).main(rest)
    except ModuleNotFoundError as e:
        code = _missing_extra(command, e)
        if code is None:
            raise
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except KeyError as e:
        print(f"fistd {command}: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as e:
        print(f"fistd {command}: {e}", file=sys.stderr)
        return 2


def _int_at_least(option: str, low: int):
    """An argparse type: an integer >= ``low``, with an error that names ``option``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be a whole number, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{option} must be at least {low}, got {v}")
        return v

    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fistd", description=plain(__doc__))
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("objects", help="list the YCB objects and their masses")
    p.set_defaults(run=_objects)
    p = sub.add_parser(
        "demo",
        help="an exploration of a YCB object by a scripted policy (spread pokes by default) or an agent",
        description="Touches a YCB object with a scripted policy (by default pokes from evenly spread "
        "sides) or a trained agent, and reports what was sensed and, on a support-set object, the "
        "classifier's verdict.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--object", default="025_mug", help="YCB id (see 'fistd objects')")
    p.add_argument(
        "--pokes",
        type=_int_at_least("--pokes", 1),
        default=argparse.SUPPRESS,  # absent: DEMO_POKES, or a trained policy's own budget
        help=f"number of touches (default: {DEMO_POKES}; a trained policy's: its training budget)",
    )
    p.add_argument(
        "--policy",
        type=_demo_policy,
        default="spread",
        help="a scripted policy of fistd.policies (" + ", ".join(POLICIES) + "), or a trained agent: "
        "trained:<name> (the shipped agents/checkpoints: recognition-sides, recognition, grasp, "
        "lookahead-student-sides, ...) or a checkpoint .zip or .pt (needs fistd[train])",
    )
    p.add_argument(
        "--seed", type=_int_at_least("--seed", 0), default=0, help="seed of the pose and the poke order"
    )
    p.add_argument("--table", action="store_true", help="the object rests on a table (table=True)")
    p.add_argument(
        "--movable", action="store_true", help="... and touches push it (movable=True; implies --table)"
    )
    p.add_argument(
        "--save",
        type=Path,
        default=None,
        help="write a picture (.png: the last frame; .gif, .mp4: every touch) or the episode in 3-D "
        "(.glb: object, contacts, normals, free space, uGPIS surface; .ply: the cloud)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_demo)
    delegated = [
        ("table1", "fistd.recognition.table1", "Table I: recognition accuracy on the tactile test set"),
        ("table2", "fistd.table2", "Table II: grasps on raw, uGPIS and full-model clouds"),
        ("table3", "fistd.table3", "Table III: the whole framework, touch to a held grasp"),
        ("grasp-table", "fistd.grasp", "top-ranked full-model grasp on every YCB object, held or not"),
        ("reconstruction", "fistd.reconstruction", "uGPIS vs GPIS Chamfer table after scripted pokes"),
        ("train-classifier", "fistd.recognition.train", "train Triangle-Net (on the env's episodes)"),
        ("recognition-curve", "fistd.recognition.curve", "recognition accuracy against touches"),
        ("explore", "fistd.explore_ui", "sample an object by hand in the browser (Section IV-A)"),
        ("figures", "fistd.figures", "the docs' reconstruction, grasp and policy pictures"),
    ]
    for name, module, text in delegated:
        p = sub.add_parser(name, help=text, add_help=False)
        p.set_defaults(run=None, module=module)
    args, rest = parser.parse_known_args(argv)
    if args.run is None:
        return _delegate(args.command, args.module, rest)
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        return args.run(args)
    except ModuleNotFoundError as e:
        code = _missing_extra(args.command, e)
        if code is None:
            raise
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `fistd objects | head`
        return 0
    except KeyError as e:
        print(f"fistd: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as e:
        print(f"fistd: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
