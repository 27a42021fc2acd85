"""``fistd table1``: Table I reproduced — top-1/top-5 accuracy of Triangle-Net, PointNet and DGCNN
trained with and without Alg. 1, on the tactile test set, beside the paper's numbers; also the
registration rate of the Recognizer. Writes the table into docs/recognition.md."""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fistd.recognition import testset
from fistd.recognition.recognizer import SUPPORT_SET, Recognizer
from fistd.text import plain

PAPER = {  # Table I of the paper, %
    ("pointnet", False): (12.3, 37.0),
    ("dgcnn", False): (8.2, 30.1),
    ("triangle", False): (43.8, 67.1),
    ("pointnet", True): (19.2, 38.4),
    ("dgcnn", True): (15.1, 39.7),
    ("triangle", True): (47.9, 76.7),
}
NAMES = {"pointnet": "PointNet", "dgcnn": "DGCNN", "triangle": "Triangle-Net"}
DOC = Path("docs/recognition.md")  # relative to the working directory (the repository root)


def _topk(prob: np.ndarray, k: int) -> list[int]:
    return [int(i) for i in np.argsort(-prob)[:k]]


def evaluate(
    kind: str, model, classes: list[str], obs: list[dict], tmp: Path
) -> tuple[list[np.ndarray], Path | None]:
    """Probabilities of every observation (Triangle-Net through the Rust inference path)."""
    if kind == "triangle":
        from fistd import _core
        from fistd.recognition.models import export_triangle_net
        from fistd.recognition.train import SCALE_INVARIANT, TRIPLETS_PER_POINT

        path = tmp / "tn.safetensors"
        export_triangle_net(model, classes, str(path), TRIPLETS_PER_POINT, SCALE_INVARIANT)
        net = _core.TriangleNet(str(path))
        return [net.classify(o["points"], o["normals"], 0) for o in obs], path
    import torch

    out = []
    with torch.no_grad():
        for o in obs:
            x = torch.from_numpy(o["points"].astype(np.float32))[None]
            out.append(torch.softmax(model(x), dim=1)[0].numpy())
    return out, None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fistd table1``."""
    ap = argparse.ArgumentParser(prog="fistd table1", description=plain(__doc__))
    ap.add_argument("--test-set", type=Path, default=testset.DEFAULT_PATH)
    ap.add_argument("--per-class", type=int, default=160)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--models", nargs="+", default=["triangle", "pointnet", "dgcnn"])
    ap.add_argument(
        "--weights",
        type=Path,
        default=None,
        help="evaluate these Triangle-Net weights as 'aug' instead of training",
    )
    ap.add_argument("--no-doc", action="store_true", help="print only; do not rewrite docs/recognition.md")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for training (default 1)")
    ap.add_argument("--dgcnn-per-class", type=int, default=None, help="DGCNN's samples per object")
    ap.add_argument("--dgcnn-epochs", type=int, default=None, help="DGCNN's epochs")
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    from fistd.recognition.train import train_model

    classes = list(SUPPORT_SET)
    if not a.test_set.is_file():
        print(f"building the tactile test set at {a.test_set}")
        testset.build(classes, a.test_set)
    obs = testset.load(a.test_set)
    truth = [classes.index(o["id"]) for o in obs]
    rows: dict[tuple[str, bool], tuple[float, float, float]] = {}
    budgets: dict[tuple[str, bool], str] = {}
    reg_line = ""
    with tempfile.TemporaryDirectory() as td:
        jobs = [(kind, aug) for aug in (False, True) for kind in a.models if kind != "none"]
        if a.weights is not None:
            jobs = [j for j in jobs if j != ("triangle", True)] + [("triangle", True)]
        for kind, aug in jobs:
            if kind == "triangle" and aug and a.weights is not None:
                from fistd import _core

                path = a.weights
                net = _core.TriangleNet(str(path))
                probs, secs = [net.classify(o["points"], o["normals"], 0) for o in obs], float("nan")
            else:
                per_class, epochs = a.per_class, a.epochs
                if kind == "dgcnn":
                    per_class = a.dgcnn_per_class or per_class
                    epochs = a.dgcnn_epochs or epochs
                model, secs = train_model(kind, classes, partial=aug, per_class=per_class, epochs=epochs)
                budgets[(kind, aug)] = f"{per_class} samples/object × {epochs} epochs, {secs:.0f} s"
                probs, path = evaluate(kind, model, classes, obs, Path(td))
            t1 = 100 * np.mean([_topk(p, 1)[0] == t for p, t in zip(probs, truth, strict=True)])
            t5 = 100 * np.mean([t in _topk(p, 5) for p, t in zip(probs, truth, strict=True)])
            rows[(kind, aug)] = (t1, t5, secs)
            tag = "aug" if aug else "w/o aug"
            print(f"{NAMES[kind]} {tag}: top-1 {t1:.1f} %, top-5 {t5:.1f} % ({secs:.0f} s)")
            if kind == "triangle" and aug and path is not None:
                rec = Recognizer(path)
                t0 = time.perf_counter()
                rec._support().prepare()  # the grids are built once, not per call
                prep = time.perf_counter() - t0
                hit = tot = 0
                t0 = time.perf_counter()
                for o, t in zip(obs, truth, strict=True):
                    r = rec.recognize(o["points"], o["normals"])
                    if classes[t] in [c for c, _ in r.top5]:
                        tot += 1
                        hit += r.object_id == classes[t]
                ms = 1000 * (time.perf_counter() - t0) / len(obs)
                reg_line = (
                    f"Registration picks the true object for {hit}/{tot} observations whose true "
                    f"object is in the top-5 ({100 * hit / max(tot, 1):.1f} %); "
                    f"{ms:.0f} ms per recognize() call (after {prep:.0f} s building the "
                    "registration grids once)."
                )
                print(reg_line)
    lines = [
        "| Method | PointNet | DGCNN | Triangle-Net |",
        "|---|---|---|---|",
    ]
    for aug in (False, True):
        for j, name in ((0, "Top-1"), (1, "Top-5")):
            cells = []
            for kind in ("pointnet", "dgcnn", "triangle"):
                ours = rows.get((kind, aug))
                val = f"{ours[j]:.1f}" if ours else "—"
                cells.append(f"{val} (paper {PAPER[(kind, aug)][j]})")
            lines.append(f"| {name} Acc ({'aug' if aug else 'w/o aug'}) | " + " | ".join(cells) + " |")
    trained = "; ".join(f"{NAMES[k]} {'aug' if g else 'w/o aug'}: {b}" for (k, g), b in budgets.items())
    if a.weights is not None:
        trained += f"; Triangle-Net aug: the weights {a.weights.name} (not retrained)"
    table = "\n".join(lines) + f"\n\n{len(obs)} test observations. {reg_line}\n\nTraining: {trained}.\n"
    print(table)
    if not a.no_doc and DOC.is_file():  # run from the repository root to update the docs
        s = DOC.read_text()
        b, e = "<!-- table1 -->", "<!-- /table1 -->"
        if b in s and e in s:
            s = s[: s.index(b) + len(b)] + "\n" + table + s[s.index(e) :]
            DOC.write_text(s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
