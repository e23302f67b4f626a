"""Small building blocks shared by the world model and the agent (DreamerV3 style).

symlog/symexp squash targets of unknown scale; two-hot regression over symlog-spaced bins
gives the reward head and the critic scale-free losses; layer-normed SiLU MLPs everywhere.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(torch.abs(x))


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(torch.abs(x))


class TwoHot:
    """Two-hot encoding of scalars over bins that are uniform in symlog space."""

    def __init__(self, bins: int = 63, low: float = -20.0, high: float = 20.0):
        self.bins = torch.linspace(low, high, bins)

    def to(self, device) -> "TwoHot":
        self.bins = self.bins.to(device)
        return self

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(...,) values -> (..., bins) weights on the two neighbouring bins of symlog(x)."""
        y = symlog(x).clamp(self.bins[0], self.bins[-1])
        idx = torch.searchsorted(self.bins, y.contiguous(), right=True).clamp(1, len(self.bins) - 1)
        lo, hi = self.bins[idx - 1], self.bins[idx]
        w_hi = ((y - lo) / (hi - lo)).clamp(0, 1)
        out = torch.zeros(*y.shape, len(self.bins), device=y.device)
        out.scatter_(-1, (idx - 1).unsqueeze(-1), (1 - w_hi).unsqueeze(-1))
        out.scatter_add_(-1, idx.unsqueeze(-1), w_hi.unsqueeze(-1))
        return out

    def decode(self, logits: torch.Tensor) -> torch.Tensor:
        """Expected value: symexp of the probability-weighted symlog bins."""
        return symexp((F.softmax(logits, -1) * self.bins).sum(-1))

    def loss(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return -(self.encode(target) * F.log_softmax(logits, -1)).sum(-1)


class MLP(nn.Module):
    """Linear -> LayerNorm -> SiLU blocks, then a linear output (zero-init if asked, as
    DreamerV3 does for the reward head and critic so early predictions are ~0)."""

    def __init__(self, inp: int, out: int, hidden: int = 256, layers: int = 2,
                 zero_out: bool = False):
        super().__init__()
        mods: list[nn.Module] = []
        d = inp
        for _ in range(layers):
            mods += [nn.Linear(d, hidden, bias=False), nn.LayerNorm(hidden), nn.SiLU()]
            d = hidden
        self.body = nn.Sequential(*mods)
        self.head = nn.Linear(d, out)
        if zero_out:
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x))


def unimix_logits(logits: torch.Tensor, mix: float = 0.01) -> torch.Tensor:
    """Mix 1 % uniform into a categorical (keeps KL finite, DreamerV3's unimix)."""
    probs = F.softmax(logits, -1)
    probs = (1 - mix) * probs + mix / probs.shape[-1]
    return torch.log(probs)
