"""Triangle-Net trained on what the env sees: sparse clouds of the env's own episodes (pokes in
five patterns and strokes, 3–256 touches; ``fistd._core.tactile_samples``) together with Alg. 1's
dense patches, fresh every epoch; then temperature scaling on held-out episodes, so that the
recognition reward is a probability that can be trusted. ``fistd train-classifier --data
tactile`` runs it; hyper-parameters are at the top."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from fistd import _core
from fistd.recognition.dataset import descriptors, make_samples

PER_CLASS = 400  # episodes per object per epoch (fresh ones every epoch)
ALG1_PER_CLASS = 32  # Alg. 1 patches per object per epoch (512 points, as the paper trains)
EPOCHS = 20
BATCH = 64
LR = 2e-3
MLP = (64, 128, 512)  # grown from (32, 64, 256) towards the paper's (64, 128, 1024)
HEAD = (256, 128)
TRIPLETS_PER_POINT = 2
MAX_TRIPLETS = 512
BUDGET = (3, 256)
CALIBRATION_PER_CLASS = 60  # held-out episodes per object for the temperature


def tactile_envs(ids: Sequence[str]):
    """The poke- and move-mode env cores the samples are episodes of: every id a candidate, so
    the workspace is the env's over that set."""
    from fistd.envs.tactile_explore import TactileExploreEnv

    kw = dict(objects=list(ids), observe_variance=False, max_touches=BUDGET[1])
    return TactileExploreEnv(action_mode="poke", **kw)._core, TactileExploreEnv(
        action_mode="move", **kw
    )._core


def episode_batch(envs, labels: np.ndarray, seed: int, patterns: Sequence[str] | None = None, budget=BUDGET):
    """Descriptors ``(N, MAX_TRIPLETS, 24)``, contacts, patterns and budgets of ``len(labels)``
    episodes."""
    return _core.tactile_samples(
        envs[0],
        envs[1],
        [int(x) for x in labels],
        int(seed),
        patterns=None if patterns is None else list(patterns),
        budget=tuple(budget),
        per_point=TRIPLETS_PER_POINT,
        max_triplets=MAX_TRIPLETS,
        scale_invariant=False,
    )


def train_tactile(
    ids: Sequence[str],
    per_class: int = PER_CLASS,
    epochs: int = EPOCHS,
    seed: int = 0,
    progress: bool = True,
):
    """Trains Triangle-Net on episodes and Alg. 1 patches of ``ids``; returns ``(model,
    temperature, seconds)``. Ctrl-C stops early and keeps the model trained so far."""
    import torch
    from torch import nn

    from fistd.recognition.models import TriangleNet

    torch.manual_seed(seed)
    k = len(ids)
    model = TriangleNet(k, mlp=MLP, head=HEAD)
    envs = tactile_envs(ids)
    rng = np.random.default_rng(seed)
    n_tactile = per_class * k
    n_alg1 = ALG1_PER_CLASS * k
    steps_per_epoch = (n_tactile + BATCH - 1) // BATCH + 8 + (n_alg1 + BATCH - 1) // BATCH
    opt = torch.optim.Adam(model.parameters(), lr=LR, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=LR, total_steps=epochs * steps_per_epoch)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=epochs * steps_per_epoch, desc="train triangle (tactile)", unit="batch")
    t0 = time.perf_counter()
    try:
        for ep in range(epochs):
            # Fresh data every epoch: episodes (Rust, parallel) and Alg. 1 patches.
            labels = rng.permutation(np.repeat(np.arange(k), per_class))
            desc, contacts, *_ = episode_batch(envs, labels, seed * 1_000_003 + ep)
            pts, nrm, lab1 = make_samples(ids, ALG1_PER_CLASS, seed * 7 + ep + 1, partial=True)
            batches = [("t", idx) for idx in bucketed(contacts, rng)]
            order1 = rng.permutation(n_alg1)
            batches += [("a", order1[s : s + BATCH]) for s in range(0, n_alg1, BATCH)]
            rng.shuffle(batches)
            model.train()
            for kind, idx in batches:
                if kind == "t":
                    # Only the real triplets (and repeats, which max pooling ignores) of the bucket.
                    width = triplet_width(contacts[idx].max())
                    x = torch.from_numpy(np.ascontiguousarray(desc[idx, :width]))
                    y = torch.from_numpy(labels[idx].astype(np.int64))
                else:
                    x = torch.from_numpy(
                        descriptors(pts[idx], nrm[idx], TRIPLETS_PER_POINT, False, ep * 997 + int(idx[0]))
                    )
                    y = torch.from_numpy(lab1[idx])
                if len(y) < 2:
                    continue
                loss = nn.functional.cross_entropy(model(x), y)
                opt.zero_grad()
                loss.backward()
                opt.step()
                if sched.last_epoch + 1 < sched.total_steps:
                    sched.step()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(epoch=ep, loss=f"{loss.item():.3f}")
    except KeyboardInterrupt:
        print("interrupted: keeping the model trained so far")
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    model.eval()
    temperature = fit_temperature(model, envs, k, seed)
    return model, temperature, seconds


def triplet_width(contacts: int) -> int:
    """Descriptors a sample of ``contacts`` points really has, rounded up to a bucket width."""
    need = min(TRIPLETS_PER_POINT * int(contacts), MAX_TRIPLETS)
    width = 32
    while width < need:
        width *= 2
    return min(width, MAX_TRIPLETS)


def bucketed(contacts: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Batches of sample indices with similar contact counts (so a batch's descriptor tensor is
    as wide as its largest sample needs: most episodes have a few dozen contacts, not 256)."""
    widths = np.array([triplet_width(c) for c in contacts])
    out = []
    for w in np.unique(widths):
        idx = rng.permutation(np.flatnonzero(widths == w))
        out += [idx[s : s + BATCH] for s in range(0, len(idx), BATCH)]
    return out


def logits_of(model, desc: np.ndarray) -> np.ndarray:
    import torch

    out = []
    with torch.no_grad():
        for s in range(0, len(desc), 256):
            out.append(model(torch.from_numpy(desc[s : s + 256])).numpy())
    return np.concatenate(out).astype(np.float64)


def fit_temperature(model, envs, k: int, seed: int) -> float:
    """Temperature scaling (Guo et al. 2017): the T > 0 minimising the NLL of softmax(logits / T)
    on held-out episodes (seeds disjoint from training's)."""
    labels = np.repeat(np.arange(k), CALIBRATION_PER_CLASS)
    desc, *_ = episode_batch(envs, labels, 0xCA11B ^ (seed * 31 + 17))
    return temperature_for(logits_of(model, desc), labels)


def temperature_for(logits: np.ndarray, labels: np.ndarray) -> float:
    """The NLL-minimising temperature of ``logits`` for ``labels`` (golden-section on log T)."""

    def nll(log_t: float) -> float:
        z = logits / np.exp(log_t)
        z = z - z.max(axis=1, keepdims=True)
        return float(np.mean(np.log(np.exp(z).sum(axis=1)) - z[np.arange(len(labels)), labels]))

    lo, hi = np.log(0.05), np.log(20.0)
    g = (np.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = nll(a), nll(b)
    for _ in range(60):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = nll(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = nll(b)
    return float(np.exp(0.5 * (lo + hi)))
