"""``fistd train-classifier``: trains Triangle-Net (or a baseline) and exports the weights.

``--data tactile`` (default for Triangle-Net): the env's own sparse episodes and Alg. 1's patches,
then temperature scaling (``fistd.recognition.tactile_train``); ``--data alg1``: Alg. 1 samples
only, as the paper trains. Hyper-parameters are at the top of each module."""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fistd.recognition.dataset import descriptors, make_samples
from fistd.recognition.recognizer import DEFAULT_WEIGHTS, SUPPORT_SET
from fistd.text import plain

PER_CLASS = 160  # Alg. 1 samples per object (fresh triplets are drawn every epoch)
EPOCHS = 6
BATCH = 32
LR = 2e-3
TRIPLETS_PER_POINT = 2  # 1,024 triplets per 512-point cloud (paper: 4,096)
SCALE_INVARIANT = False


def train_model(
    kind: str,
    ids: Sequence[str],
    partial: bool = True,
    per_class: int = PER_CLASS,
    epochs: int = EPOCHS,
    seed: int = 0,
    progress: bool = True,
    triplets_per_point: int = TRIPLETS_PER_POINT,
    scale_invariant: bool = SCALE_INVARIANT,
):
    """Trains ``kind`` (``"triangle"``, ``"pointnet"``, ``"dgcnn"``); returns ``(model, seconds)``.
    Ctrl-C stops early and returns the model trained so far."""
    import torch
    from torch import nn

    from fistd.recognition.models import DGCNN, PointNet, TriangleNet

    torch.manual_seed(seed)
    k = len(ids)
    model: nn.Module = {"triangle": TriangleNet, "pointnet": PointNet, "dgcnn": DGCNN}[kind](k)
    pts, nrm, lab = make_samples(ids, per_class, seed, partial=partial, progress=progress)
    opt = torch.optim.Adam(model.parameters(), lr=LR, weight_decay=1e-4)
    steps = epochs * ((len(lab) + BATCH - 1) // BATCH)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=LR, total_steps=steps)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc=f"train {kind}", unit="batch")
    try:
        for ep in range(epochs):
            model.train()
            order = rng.permutation(len(lab))
            for s in range(0, len(order), BATCH):
                idx = order[s : s + BATCH]
                if len(idx) < 2:
                    continue
                if kind == "triangle":
                    x = torch.from_numpy(
                        descriptors(
                            pts[idx],
                            nrm[idx],
                            triplets_per_point,
                            scale_invariant,
                            seed * 7919 + ep * 1000 + s,
                        )
                    )
                else:
                    x = torch.from_numpy(pts[idx])
                loss = nn.functional.cross_entropy(model(x), torch.from_numpy(lab[idx]))
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(epoch=ep, loss=f"{loss.item():.3f}")
    except KeyboardInterrupt:
        print("interrupted: keeping the model trained so far")
    finally:
        if bar is not None:
            bar.close()
    return model.eval(), time.perf_counter() - t0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fistd train-classifier``."""
    ap = argparse.ArgumentParser(prog="fistd train-classifier", description=plain(__doc__))
    ap.add_argument(
        "--ids", nargs="+", default=list(SUPPORT_SET), help="YCB ids (default: the 24 of the support set)"
    )
    ap.add_argument("--model", choices=["triangle", "pointnet", "dgcnn"], default="triangle")
    ap.add_argument(
        "--data",
        choices=["tactile", "alg1"],
        default="tactile",
        help="tactile: the env's episodes + Alg. 1 (Triangle-Net only); alg1: Alg. 1 only (default: tactile)",
    )
    ap.add_argument("--per-class", type=int, default=PER_CLASS)
    ap.add_argument("--epochs", type=int, default=EPOCHS)
    ap.add_argument("--no-aug", action="store_true", help="full models with SO(3) rotation only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out", type=Path, default=None, help="output file (.safetensors for triangle, .pt otherwise)"
    )
    a = ap.parse_args(argv)
    import torch

    if a.data == "tactile":
        if a.model != "triangle":
            ap.error("--data tactile trains Triangle-Net only (the env's classifier)")
        from fistd.recognition import tactile_train as tt
        from fistd.recognition.models import export_triangle_net

        epochs = a.epochs if a.epochs != EPOCHS else tt.EPOCHS
        model, temperature, secs = tt.train_tactile(a.ids, epochs=epochs, seed=a.seed)
        out = a.out or DEFAULT_WEIGHTS
        export_triangle_net(model, list(a.ids), str(out), tt.TRIPLETS_PER_POINT, False, temperature)
        print(
            f"trained Triangle-Net on {len(a.ids)} objects' episodes in {secs:.0f} s "
            f"(temperature {temperature:.3f}); wrote {out}"
        )
        return 0
    model, secs = train_model(
        a.model, a.ids, partial=not a.no_aug, per_class=a.per_class, epochs=a.epochs, seed=a.seed
    )
    if a.model == "triangle":
        from fistd.recognition.models import export_triangle_net

        out = a.out or DEFAULT_WEIGHTS
        export_triangle_net(model, list(a.ids), str(out), TRIPLETS_PER_POINT, SCALE_INVARIANT)
    else:
        out = a.out or Path(f"{a.model}.pt")
        torch.save({"state_dict": model.state_dict(), "classes": list(a.ids)}, out)
    print(f"trained {a.model} on {len(a.ids)} objects in {secs:.0f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
