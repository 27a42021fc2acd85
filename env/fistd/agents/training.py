"""What every training script of ``agents/`` shares: checkpoints with a JSON sidecar, periodic
held-out evaluation, and the learning curve (CSV and PNG)."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from fistd.agents.evaluation import evaluate, load_trained, summary_line

EVAL_EPISODES = 48  # two per support-set object
EVAL_SEED = 2_000_000  # held out: training episodes draw their poses from other seeds


def stop_on_sigterm() -> None:
    """Makes SIGTERM (a scheduler's or ``kill``'s stop) end training as Ctrl-C does: the scripts
    catch the KeyboardInterrupt, save and evaluate. (A background job started from a
    non-interactive shell ignores SIGINT, so ``kill -INT`` cannot do it there.)"""

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)


def resumed_steps(checkpoint: Path, counted: int) -> int:
    """The env steps a checkpoint was trained for: its sidecar's count where it has one (a model
    saved by a run that reset its counter counts only that run's steps), else ``counted``."""
    sidecar = Path(checkpoint).with_suffix(".json")
    if sidecar.exists():
        return max(counted, int(json.loads(sidecar.read_text()).get("timesteps", 0)))
    return counted


class TrainingRun:
    """Saves ``model`` to ``<out>.zip`` + ``<out>.json`` and evaluates it every ``every`` env steps
    on ``eval_episodes`` held-out episodes with the training reward; rows go to
    ``<out>.curve.csv`` (and ``<out>.curve.png`` at :meth:`finish`).

    The policy of the evaluation with the highest mean return so far is also kept, as
    ``<out>-best.zip`` + ``.json`` (the sidecar says at which step and what it scored): PPO's
    return can peak and then fall (docs/agents.md), and the last policy is then not the best one.
    The evaluation seeds (``EVAL_SEED`` on) are not the harness's default held-out seeds, so a
    policy picked here is still measured on episodes it was not picked on.

    With ``posterior_weight`` (a run trained with :func:`fistd.agents.posterior.vec_posterior_reward`)
    the evaluation also scores the posterior verdict, and its return adds ``posterior_weight`` ×
    that verdict, as the training reward does."""

    def __init__(
        self,
        model,
        out: Path,
        env_kwargs: dict[str, Any],
        meta: dict[str, Any],
        every: int,
        resumed_from: Path | None = None,
        eval_episodes: int = EVAL_EPISODES,
        posterior_weight: float = 0.0,
    ) -> None:
        self.model = model
        self.out = out
        self.kw = env_kwargs
        self.meta = dict(meta)
        self.meta["env_kwargs"] = {k: v for k, v in env_kwargs.items() if k != "objects"}
        self.meta["objects"] = list(env_kwargs["objects"])
        self.every = every
        self.eval_episodes = int(eval_episodes)
        self.posterior_weight = float(posterior_weight)
        self.meta["eval"] = {"episodes": self.eval_episodes, "seed": EVAL_SEED}
        if self.posterior_weight:
            self.meta["posterior_weight"] = self.posterior_weight
        self.best = self.out.with_name(self.out.name + "-best")
        self.best_return = -np.inf
        self.rows: list[dict[str, Any]] = []
        self.t0 = time.perf_counter()
        if resumed_from is not None:
            self._continue(resumed_from)
        out.parent.mkdir(parents=True, exist_ok=True)

    def _continue(self, checkpoint: Path) -> None:
        """A resumed run carries on the checkpoint's wall time and learning curve (its sidecar and
        ``.curve.csv``, where they exist), so the curve and the reported time cover the whole
        training, not only the last leg."""
        sidecar = checkpoint.with_suffix(".json")
        if sidecar.exists():
            before = json.loads(sidecar.read_text())
            self.t0 -= float(before.get("wall_seconds", 0.0))
            self.meta["resumed_from"] = before.get("resumed_from", []) + [str(checkpoint)]
        curve = checkpoint.with_suffix(".curve.csv")
        if curve.exists():
            with open(curve, newline="") as f:
                self.rows = [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]
        best = checkpoint.with_name(checkpoint.stem + "-best.json")
        # Resumed into the same stem: the kept best is overwritten only by a better one.
        if best.resolve() == self.best.with_suffix(".json").resolve() and best.exists():
            self.best_return = float(json.loads(best.read_text())["best"]["eval_return"])

    def save(self) -> None:
        self.model.save(str(self.out.with_suffix(".zip")))
        self.meta["timesteps"] = int(self.model.num_timesteps)
        self.meta["wall_seconds"] = round(time.perf_counter() - self.t0, 1)
        self.out.with_suffix(".json").write_text(json.dumps(self.meta, indent=2))

    def evaluate(self) -> dict[str, Any]:
        self.save()
        policy = load_trained(str(self.out.with_suffix(".zip")))
        kw = self.kw
        w = self.posterior_weight
        r = evaluate(
            policy,
            kw["reward"],
            kw["max_touches"],
            self.eval_episodes,
            EVAL_SEED,
            kw["objects"],
            posterior=w > 0,
        )
        if w:
            r["mean"]["return"] += w * r["mean"]["top1_posterior"]
        returns = [e["r"] for e in self.model.ep_info_buffer] or [float("nan")]
        row = {
            "env_steps": int(self.model.num_timesteps),
            "wall_seconds": round(time.perf_counter() - self.t0, 1),
            "train_return": float(np.mean(returns)),
        } | {f"eval_{k}": v for k, v in r["mean"].items()}
        self.rows.append(row)
        with open(self.out.with_suffix(".curve.csv"), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            w.writeheader()
            w.writerows(self.rows)
        if row["eval_return"] > self.best_return:
            self._keep_best(row)
        for k in ("top1", "grasp_success", "coverage", "return"):
            if r["mean"][k] is not None:
                self.model.logger.record(f"eval/{k}", r["mean"][k])
        print(
            f"[{row['env_steps']} steps, {row['wall_seconds']:.0f} s] "
            f"train return {row['train_return']:.3f}; " + summary_line(r),
            flush=True,
        )
        return r

    def _keep_best(self, row: dict[str, Any]) -> None:
        self.best_return = float(row["eval_return"])
        shutil.copyfile(self.out.with_suffix(".zip"), self.best.with_suffix(".zip"))
        meta = dict(self.meta) | {"best": {k: row[k] for k in ("env_steps", "wall_seconds", "eval_return")}}
        self.best.with_suffix(".json").write_text(json.dumps(meta, indent=2))

    def callback(self):
        """An SB3 callback that evaluates every ``every`` env steps."""
        from stable_baselines3.common.callbacks import BaseCallback

        run = self

        class EvaluateEvery(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.next = run.every

            def _on_training_start(self) -> None:
                # A resumed model starts at its own step count.
                self.next = (self.model.num_timesteps // run.every + 1) * run.every

            def _on_step(self) -> bool:
                if self.num_timesteps >= self.next:
                    self.next += run.every
                    run.evaluate()
                return True

        return EvaluateEvery()

    def finish(self) -> None:
        """A last evaluation, the learning-curve PNG, and the final checkpoint."""
        self.evaluate()
        write_curve_png(self.rows, self.out.with_suffix(".curve.png"), self.meta.get("task", ""))
        print(
            f"saved {self.out.with_suffix('.zip')} "
            f"({self.meta['timesteps']} steps, {self.meta['wall_seconds']:.0f} s)"
        )


def _number(text: str) -> float | int | None:
    """A CSV cell back as the number it was written from (empty: ``None``)."""
    if text == "":
        return None
    value = float(text)
    return int(value) if value.is_integer() and "." not in text else value


def write_curve_png(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Learning curve: training and held-out return, held-out accuracy / grasp success, against env
    steps."""
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["env_steps"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(x, [r["train_return"] for r in rows], "o-", label="training return")
    ax.plot(x, [r["eval_return"] for r in rows], "s-", label="held-out return")
    for key, label in [("eval_top1", "held-out top-1"), ("eval_grasp_success", "held-out grasp success")]:
        if all(r.get(key) is not None for r in rows):
            ax.plot(x, [r[key] for r in rows], "^--", label=label)
    ax.set_xlabel("env steps")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
