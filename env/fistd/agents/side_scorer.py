"""A policy head that scores each side on its own: the same small network rates every side of a
side-choice env (``fistd.agents.sides``) from that side's geometry and the episode's context.

The default side-choice policy maps the pooled features to ``n`` logits with one linear layer, so
it has to learn each side's logit separately, and nothing it learns about side 3 carries over to
side 17. Here the logit of side ``k`` is ``f(s_k, g)``: one MLP ``f`` shared by all sides, ``g`` the
episode's features (``TactileCloudExtractor``: the pooled contacts, the belief, the sides used),
``s_k`` what the observation says about that side:

- its direction ``d_k`` and whether it was poked;
- how close it is to the sides already poked (the largest ``d_k · d_j`` over used ``j``);
- what the contacts say about the line it pokes along (through the workspace centre, towards
  ``-d_k``): the distance of the nearest contact to that line and how far along the line it lies
  (where the probe will likely stop), the share of contacts whose normal faces ``d_k`` and the
  largest ``n_i · d_k`` (whether that side of the object has been felt).

A rule such as "poke the side farthest from those poked" (what spread pokes do) or "poke where
the contacts do not yet explain the surface" is then one function of ``s_k`` for every side, the
equivariance the task has: turning the lattice turns the choice. Use it with
``agents/train_ppo.py --sides N --maskable --side-scorer``.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableMultiInputActorCriticPolicy
from torch import nn

from fistd.agents.extractor import TactileCloudExtractor
from fistd.policies import fibonacci_directions

__all__ = ["SIDE_FEATURES", "SideFeatureExtractor", "SideScoringPolicy", "side_features"]

#: Features per side: direction (3), used, nearest used, nearest contact's distance to the line and
#: its position along it, share of normals facing the side, largest normal alignment.
SIDE_FEATURES = 9


def side_features(
    points: torch.Tensor, normals: torch.Tensor, mask: torch.Tensor, used: torch.Tensor, dirs: torch.Tensor
) -> torch.Tensor:
    """``(B, n, SIDE_FEATURES)`` per-side features (module doc) of a batch of observations:
    ``points``/``normals`` ``(B, N, 3)`` (workspace units), ``mask`` ``(B, N)``, ``used`` ``(B, n)``,
    ``dirs`` ``(n, 3)`` unit side directions. Padded contacts never count; with no contact the
    contact features are 0 (and 2 for the distance: farther than any contact can be)."""
    b, n = used.shape[0], dirs.shape[0]
    m = mask.unsqueeze(1)  # (B, 1, N)
    has = (mask.sum(dim=1) > 0).float().view(b, 1)
    along = torch.einsum("bpi,ki->bkp", points, dirs)  # (B, n, N): t_i = c_i · d_k
    sq = (points * points).sum(dim=-1).unsqueeze(1)  # (B, 1, N)
    perp = (sq - along * along).clamp(min=0.0).sqrt()  # distance of c_i to the line through 0 along d_k
    perp = perp + (1.0 - m) * 10.0  # padding never nearest
    nearest, idx = perp.min(dim=2)  # (B, n)
    nearest_along = torch.gather(along, 2, idx.unsqueeze(-1)).squeeze(-1) * has
    nearest = torch.where(has > 0, nearest, torch.full_like(nearest, 2.0))
    facing = torch.einsum("bpi,ki->bkp", normals, dirs)  # (B, n, N): n_i · d_k
    count = mask.sum(dim=1).clamp(min=1.0).view(b, 1)
    share_facing = ((facing > 0.5).float() * m).sum(dim=2) / count
    max_facing = ((facing - (1.0 - m) * 10.0).max(dim=2).values) * has
    cos = dirs @ dirs.T  # (n, n)
    near_used = (cos.unsqueeze(0) - (1.0 - used.unsqueeze(1)) * 10.0).max(dim=2).values  # (B, n)
    near_used = torch.where(used.sum(dim=1, keepdim=True) > 0, near_used, torch.full_like(near_used, -1.0))
    per_side = [
        dirs.unsqueeze(0).expand(b, n, 3),
        used.unsqueeze(-1),
        near_used.unsqueeze(-1),
        nearest.unsqueeze(-1),
        nearest_along.unsqueeze(-1),
        share_facing.unsqueeze(-1),
        max_facing.unsqueeze(-1),
    ]
    return torch.cat(per_side, dim=-1)


class SideFeatureExtractor(TactileCloudExtractor):
    """``TactileCloudExtractor``'s features ``g`` followed by every side's ``s_k``, flattened: the
    input :class:`SideScoringPolicy` splits again. Needs a side-choice observation
    (``sides_used``)."""

    def __init__(
        self, observation_space: spaces.Dict, point_width: int = 128, grid_features: int = 64
    ) -> None:
        if "sides_used" not in observation_space.spaces:
            raise ValueError(
                "SideFeatureExtractor needs a side-choice env's 'sides_used' (fistd.agents.sides)"
            )
        super().__init__(observation_space, point_width, grid_features)
        n = observation_space["sides_used"].shape[0]
        self.context_dim = self._features_dim
        self._features_dim = self.context_dim + n * SIDE_FEATURES
        self.register_buffer("dirs", torch.as_tensor(fibonacci_directions(n), dtype=torch.float32))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        g = super().forward(obs)
        s = side_features(obs["points"], obs["normals"], obs["mask"], obs["sides_used"], self.dirs)
        return torch.cat([g, s.flatten(start_dim=1)], dim=1)


class _SideScorer(nn.Module):
    """Logits ``f(s_k, g)`` of every side from the flattened features of :class:`SideFeatureExtractor`."""

    def __init__(self, context_dim: int, n_sides: int, hidden: int = 64) -> None:
        super().__init__()
        self.context_dim, self.n_sides = context_dim, n_sides
        self.context = nn.Linear(context_dim, hidden)
        self.side = nn.Linear(SIDE_FEATURES, hidden)
        self.out = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        # a near-uniform first policy, as SB3's 0.01-gain action layer gives
        nn.init.orthogonal_(self.out[-1].weight, gain=0.01)
        nn.init.zeros_(self.out[-1].bias)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        g = latent[:, : self.context_dim]
        s = latent[:, self.context_dim :].reshape(latent.shape[0], self.n_sides, SIDE_FEATURES)
        h = self.context(g).unsqueeze(1) + self.side(s)  # (B, n, hidden)
        return self.out(h).squeeze(-1)


class SideScoringPolicy(MaskableMultiInputActorCriticPolicy):
    """sb3-contrib's masked multi-input policy whose action head is the shared side scorer; the
    value head is SB3's MLP over the same features. Its ``net_arch`` must have ``pi=[]`` (the
    scorer reads the extractor's features as they are); ``scorer_hidden`` is the width of the
    scorer's hidden layers."""

    def __init__(
        self, observation_space, action_space, lr_schedule, scorer_hidden: int = 64, **kwargs
    ) -> None:
        self.scorer_hidden = int(scorer_hidden)
        kwargs.setdefault("features_extractor_class", SideFeatureExtractor)
        arch = kwargs.get("net_arch")
        vf = list(arch.get("vf", [128, 128])) if isinstance(arch, dict) else [128, 128]
        kwargs["net_arch"] = dict(pi=[], vf=vf)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _get_constructor_parameters(self) -> dict:
        return super()._get_constructor_parameters() | {"scorer_hidden": self.scorer_hidden}

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        fx = self.features_extractor if self.share_features_extractor else self.pi_features_extractor
        self.action_net = _SideScorer(fx.context_dim, int(self.action_space.n), self.scorer_hidden)
        # _build made the optimizer over the linear head it replaced
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)
