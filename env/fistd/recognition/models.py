"""Triangle-Net, PointNet and DGCNN in PyTorch (small versions that train on 2 CPU cores)."""

from __future__ import annotations

import torch
from torch import nn


def _mlp1d(widths: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Conv1d(a, b, 1), nn.BatchNorm1d(b), nn.ReLU()]
    return nn.Sequential(*layers)


def _head(widths: list[int], k: int, dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU(), nn.Dropout(dropout)]
    layers.append(nn.Linear(widths[-1], k))
    return nn.Sequential(*layers)


class TriangleNet(nn.Module):
    """Shared MLP over triplet descriptors ``(B, T, 24)``, max over all triplets (= max over each
    point's triplets, then over points), FC head. Paper size: ``mlp=(64, 128, 1024)``,
    ``head=(512, 256)``."""

    def __init__(
        self,
        k: int,
        mlp: tuple[int, ...] = (32, 64, 256),
        head: tuple[int, ...] = (128, 64),
        dropout: float = 0.3,
    ) -> None:
        super().__init__()
        self.config = {"mlp": list(mlp), "head": list(head), "dropout": dropout}
        self.mlp = _mlp1d([24, *mlp])
        self.head = _head([mlp[-1], *head], k, dropout)

    def forward(self, desc: torch.Tensor) -> torch.Tensor:
        f = self.mlp(desc.transpose(1, 2))  # (B, C, T)
        return self.head(f.max(dim=2).values)


class PointNet(nn.Module):
    """PointNet (Qi et al.) without the T-Nets: shared MLP on centred xyz, max pool, FC head."""

    def __init__(self, k: int, mlp: tuple[int, ...] = (64, 128, 256), head: tuple[int, ...] = (128,)) -> None:
        super().__init__()
        self.mlp = _mlp1d([3, *mlp])
        self.head = _head([mlp[-1], *head], k, 0.3)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = points - points.mean(dim=1, keepdim=True)
        return self.head(self.mlp(10.0 * x.transpose(1, 2)).max(dim=2).values)


def _knn_features(x: torch.Tensor, k: int) -> torch.Tensor:
    """EdgeConv input ``(B, 2C, N, k)``: ``[x_j - x_i, x_i]`` over each point's k nearest (feature
    space) neighbours."""
    b, c, n = x.shape
    xt = x.transpose(1, 2)  # (B, N, C)
    idx = torch.cdist(xt, xt).topk(k, dim=2, largest=False).indices  # (B, N, k)
    nb = torch.gather(xt.unsqueeze(1).expand(b, n, n, c), 2, idx.unsqueeze(-1).expand(b, n, k, c))
    centre = xt.unsqueeze(2).expand(b, n, k, c)
    return torch.cat([nb - centre, centre], dim=3).permute(0, 3, 1, 2)


class DGCNN(nn.Module):
    """DGCNN (Wang et al.), small: two EdgeConv layers (k nearest neighbours recomputed in feature
    space), a shared layer on their concatenation, max pool, FC head."""

    def __init__(self, k: int, neighbours: int = 16, width: int = 64, emb: int = 256) -> None:
        super().__init__()
        self.kn = neighbours
        self.e1 = nn.Sequential(nn.Conv2d(6, width, 1, bias=False), nn.BatchNorm2d(width), nn.LeakyReLU(0.2))
        self.e2 = nn.Sequential(
            nn.Conv2d(2 * width, width, 1, bias=False), nn.BatchNorm2d(width), nn.LeakyReLU(0.2)
        )
        self.emb = nn.Sequential(
            nn.Conv1d(2 * width, emb, 1, bias=False), nn.BatchNorm1d(emb), nn.LeakyReLU(0.2)
        )
        self.head = _head([emb, 128], k, 0.3)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = 10.0 * (points - points.mean(dim=1, keepdim=True)).transpose(1, 2)
        x1 = self.e1(_knn_features(x, self.kn)).max(dim=3).values
        x2 = self.e2(_knn_features(x1, self.kn)).max(dim=3).values
        return self.head(self.emb(torch.cat([x1, x2], dim=1)).max(dim=2).values)


def _fold(
    linear_w: torch.Tensor, linear_b: torch.Tensor | None, bn: nn.Module
) -> tuple[torch.Tensor, torch.Tensor]:
    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    b = linear_b if linear_b is not None else torch.zeros_like(bn.running_mean)
    return linear_w * s[:, None], (b - bn.running_mean) * s + bn.bias


def export_triangle_net(
    model: TriangleNet,
    classes: list[str],
    path: str,
    triplets_per_point: int,
    scale_invariant: bool,
    temperature: float = 1.0,
) -> None:
    """Writes the folded (batch norm merged into the preceding linear layer) float32 weights in the
    layout ``fistd._core.TriangleNet`` reads. A calibration ``temperature`` T is folded into the
    last layer (logits / T), so every reader gets calibrated probabilities."""
    from safetensors.torch import save_file

    model = model.eval()
    tensors: dict[str, torch.Tensor] = {}
    with torch.no_grad():
        convs = [m for m in model.mlp if isinstance(m, nn.Conv1d)]
        bns = [m for m in model.mlp if isinstance(m, nn.BatchNorm1d)]
        for i, (c, bn) in enumerate(zip(convs, bns, strict=True)):
            w, b = _fold(c.weight[:, :, 0], c.bias, bn)
            tensors[f"mlp.{i}.weight"], tensors[f"mlp.{i}.bias"] = w, b
        lins = [m for m in model.head if isinstance(m, nn.Linear)]
        hbns = [m for m in model.head if isinstance(m, nn.BatchNorm1d)]
        for i, lin in enumerate(lins):
            if i < len(hbns):
                w, b = _fold(lin.weight, lin.bias, hbns[i])
            else:
                w, b = lin.weight / temperature, lin.bias / temperature
            tensors[f"head.{i}.weight"], tensors[f"head.{i}.bias"] = w, b
    tensors = {k: v.detach().float().contiguous().clone() for k, v in tensors.items()}
    meta = {
        "format": "fistd-trianglenet-1",
        "classes": "\n".join(classes),
        "triplets_per_point": str(triplets_per_point),
        "scale_invariant": "1" if scale_invariant else "0",
        "config": repr(model.config),
        "temperature": repr(float(temperature)),
    }
    save_file(tensors, path, metadata=meta)
