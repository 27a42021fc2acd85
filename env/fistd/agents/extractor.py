"""A policy network for tactile clouds: the SB3 features extractor of the fistd agents.

The observation is a set (contacts with normals, in any order, masked), a 3-D field (the
variance grid) and two small vectors (probe, budget). ``TactileCloudExtractor`` treats each as
what it is: a PointNet-style encoder — a shared MLP per contact, then masked max and mean pools,
so the features do not depend on the contacts' order or on the padding — a small 3-D CNN over the
variance grid (if observed), and the probe, the budget, the contact count and the contacts'
centroid concatenated (and the ``plan`` of a residual env, ``fistd.agents.residual``, and the
classifier's ``probabilities`` when the env observes them: ``observe_probabilities=True``, and
the ``sides_used`` of a side-choice env, ``fistd.agents.sides``). Use it
with ``policy_kwargs=dict(features_extractor_class=TactileCloudExtractor)`` on
``MultiInputPolicy``.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


class TactileCloudExtractor(BaseFeaturesExtractor):
    """Features of a ``fistd/TactileExplore-v0`` observation.

    :param point_width: width of the per-contact MLP's layers (and of each pooled feature).
    :param grid_features: features of the variance grid's CNN (ignored without the grid).
    """

    def __init__(
        self, observation_space: spaces.Dict, point_width: int = 128, grid_features: int = 64
    ) -> None:
        keys = set(observation_space.spaces)
        missing = {"points", "normals", "mask", "probe", "budget"} - keys
        if missing:
            raise ValueError(
                f"the observation lacks {sorted(missing)}; is this a fistd/TactileExplore-v0 space?"
            )
        self.has_grid = "variance" in keys
        # the next scheduled approach side of a residual env (fistd.agents.residual)
        self.has_plan = "plan" in keys
        # the classifier's belief (observe_probabilities=True), concatenated as it is
        self.n_classes = observation_space["probabilities"].shape[0] if "probabilities" in keys else 0
        # the sides already poked by a side-choice env (fistd.agents.sides)
        self.n_sides = observation_space["sides_used"].shape[0] if "sides_used" in keys else 0
        features = 2 * point_width + 3 + 1 + 1 + 3 + (grid_features if self.has_grid else 0)
        features += (3 if self.has_plan else 0) + self.n_classes + self.n_sides
        super().__init__(observation_space, features_dim=features)
        self.point_mlp = nn.Sequential(
            nn.Linear(6, 64),
            nn.ReLU(),
            nn.Linear(64, point_width),
            nn.ReLU(),
            nn.Linear(point_width, point_width),
        )
        if self.has_grid:
            g = observation_space["variance"].shape[0]
            conv = nn.Sequential(
                nn.Conv3d(1, 8, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv3d(8, 16, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv3d(16, 32, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                n = conv(torch.zeros(1, 1, g, g, g)).shape[1]
            self.grid = nn.Sequential(conv, nn.Linear(n, grid_features), nn.ReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        points, normals, mask = obs["points"], obs["normals"], obs["mask"]
        m = mask.unsqueeze(-1)  # (B, N, 1)
        f = self.point_mlp(torch.cat([points, normals], dim=-1))  # (B, N, C)
        count = mask.sum(dim=1, keepdim=True)  # (B, 1)
        has = (count > 0).float()
        # Masked max pool: padded rows cannot win; an empty cloud pools to zeros.
        pooled_max = (f - (1.0 - m) * 1e4).max(dim=1).values * has
        pooled_mean = (f * m).sum(dim=1) / count.clamp(min=1.0)
        centroid = (points * m).sum(dim=1) / count.clamp(min=1.0)
        parts = [pooled_max, pooled_mean, centroid, obs["probe"], obs["budget"], count / mask.shape[1]]
        if self.has_plan:
            parts.append(obs["plan"])
        if self.n_classes:
            parts.append(obs["probabilities"])
        if self.n_sides:
            parts.append(obs["sides_used"])
        if self.has_grid:
            parts.append(self.grid(obs["variance"].unsqueeze(1)))
        return torch.cat(parts, dim=1)
