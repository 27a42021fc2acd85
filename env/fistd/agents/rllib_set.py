"""An RLlib RLModule for PPO that reads the flattened observation as the SB3 agents' policy does:
``TactileSetPPOModule``, the set encoder of ``fistd.agents.extractor.TactileCloudExtractor`` (a
shared MLP per contact on point and normal, masked max and mean pools, so the features do not
depend on the contacts' order or the padding; the centroid, the count, the probe and the budget)
with PPO's actor and critic heads on it. ``agents/train_rllib.py --encoder set`` uses it.

The flat observation is cut back into its arrays by ``model_config["layout"]`` (each key's offset
and shape in the flattening, :func:`layout`). The variance grid is not encoded (its CNN is SB3-only
for now): a layout with ``variance`` is refused. Needs the ``[ray]`` extra (ray and torch).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.torch.torch_rl_module import TorchRLModule
from torch import nn

KEYS = ("points", "normals", "mask", "probe", "budget")


def layout(space: gym.spaces.Dict) -> dict[str, tuple[int, list[int]]]:
    """Each key's (offset, shape) in ``FlattenObservation``'s vector of a Dict observation."""
    out, at = {}, 0
    for key, sub in space.spaces.items():
        out[key] = (at, list(sub.shape))
        at += int(np.prod(sub.shape))
    return out


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TactileSetPPOModule(TorchRLModule, ValueFunctionAPI):
    """PPO's RLModule on the set encoder. ``model_config``: ``layout`` (required, see
    :func:`layout`), ``point_width`` (64), ``hidden`` (the heads' layers, [128, 128]). The encoder
    is shared by the actor and the critic, as SB3's features extractor is."""

    def setup(self) -> None:
        cfg: dict[str, Any] = dict(self.model_config or {})
        if "layout" not in cfg:
            raise ValueError(
                "TactileSetPPOModule needs model_config['layout'] (fistd.agents.rllib_set.layout)"
            )
        self.slices = {k: (int(o), tuple(s)) for k, (o, s) in cfg["layout"].items()}
        missing = set(KEYS) - set(self.slices)
        if missing:
            raise ValueError(
                f"the observation lacks {sorted(missing)}; is this a fistd/TactileExplore-v0 space?"
            )
        if "variance" in self.slices:
            raise ValueError("the set-encoder RLModule does not read the variance grid; train it with it off")
        width = int(cfg.get("point_width", 64))
        hidden = list(cfg.get("hidden", [128, 128]))
        self.point_mlp = _mlp([6, 64, width, width])
        features = 2 * width + 3 + 3 + 1 + 1  # pools, centroid, probe, budget, count
        act = int(self.action_space.shape[0])
        self.pi = _mlp([features, *hidden, 2 * act])  # mean and log-std of a diagonal Gaussian
        self.vf = _mlp([features, *hidden, 1])

    def _take(self, obs: torch.Tensor, key: str) -> torch.Tensor:
        at, shape = self.slices[key]
        n = 1
        for d in shape:
            n *= d
        return obs[:, at : at + n].reshape(obs.shape[0], *shape)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The encoder's features of a batch of flat observations (the extractor's arithmetic)."""
        points, normals, mask = self._take(obs, "points"), self._take(obs, "normals"), self._take(obs, "mask")
        m = mask.unsqueeze(-1)
        f = self.point_mlp(torch.cat([points, normals], dim=-1))
        count = mask.sum(dim=1, keepdim=True)
        has = (count > 0).float()
        # Masked max pool: padded rows cannot win; an empty cloud pools to zeros.
        pooled_max = (f - (1.0 - m) * 1e4).max(dim=1).values * has
        pooled_mean = (f * m).sum(dim=1) / count.clamp(min=1.0)
        centroid = (points * m).sum(dim=1) / count.clamp(min=1.0)
        parts = [pooled_max, pooled_mean, centroid, self._take(obs, "probe"), self._take(obs, "budget")]
        return torch.cat([*parts, count / mask.shape[1]], dim=1)

    def _forward(self, batch: dict[str, Any], **kwargs) -> dict[str, Any]:
        return {Columns.ACTION_DIST_INPUTS: self.pi(self.features(batch[Columns.OBS]))}

    def _forward_train(self, batch: dict[str, Any], **kwargs) -> dict[str, Any]:
        f = self.features(batch[Columns.OBS])
        return {Columns.ACTION_DIST_INPUTS: self.pi(f), Columns.EMBEDDINGS: f}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        """The critic's values (on the training pass's features when given)."""
        if embeddings is None:
            embeddings = self.features(batch[Columns.OBS])
        return self.vf(embeddings).squeeze(-1)
