"""Permutation-invariant, decodable set autoencoders (after PISA, Kortvelesy et al. 2023).

Encoder: elements are put in a canonical order by a content-based sort key (so the result
cannot depend on the input order), each rank r has a learned key k_r, and the embedding is
  z = rho( sum_r m_r * phi(x_r) * k_r  +  c(n) )
with m the mask and c(n) a learned cardinality embedding: fixed size for any 0..max_n.
Decoder: from a feature vector (the world model state), a categorical over the cardinality
0..max_n and, for every rank r, an element predicted from [feature, q_r]; trained against the
same canonical order, so reconstruction targets are well defined.

Sort keys (documented in docs/world_model.md): obstacles by metric distance to the ego
(sqrt((50 ds)^2 + (5 d)^2), the scales of observation_spec.py), ties by d; lanelet pieces by the
distance of their middle along Gamma, ties by their lateral offset. Padding sorts last.
All operations are on padded (batch, max_n, features) tensors with masks; no Python loops
over elements.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from l2s.world_model.nets import MLP


def obstacle_sort_key(x: torch.Tensor) -> torch.Tensor:
    dist = torch.sqrt((50.0 * x[..., 0]) ** 2 + (5.0 * x[..., 1]) ** 2)
    return dist + 1e-3 * torch.tanh(x[..., 1])


def lanelet_sort_key(x: torch.Tensor) -> torch.Tensor:
    mid = torch.abs(25.0 * (x[..., 0] + x[..., 1]))
    return mid + 1e-3 * torch.tanh(x[..., 2])


SORT_KEYS = {"obstacles": obstacle_sort_key, "lanelets": lanelet_sort_key}


def canonical_order(x: torch.Tensor, mask: torch.Tensor, key_fn) -> tuple[torch.Tensor, torch.Tensor]:
    """(x, mask) sorted by key (padding last): the order both encoder and decoder use."""
    key = key_fn(x).masked_fill(mask <= 0, float("inf"))
    order = torch.argsort(key, dim=-1, stable=True)
    xs = torch.gather(x, -2, order.unsqueeze(-1).expand_as(x))
    ms = torch.gather(mask, -1, order)
    return xs, ms


class SetEncoder(nn.Module):
    def __init__(self, features: int, max_n: int, key_fn, hidden: int = 64, out: int = 64):
        super().__init__()
        self.key_fn = key_fn
        self.phi = MLP(features, hidden, hidden, layers=2)
        self.rank_keys = nn.Parameter(torch.randn(max_n, hidden) / hidden ** 0.5 + 1.0)
        self.card = nn.Embedding(max_n + 1, hidden)
        self.rho = MLP(hidden, out, hidden, layers=1)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        mask = (mask > 0.5).to(x.dtype)
        xs, ms = canonical_order(x, mask, self.key_fn)
        e = self.phi(xs) * self.rank_keys * ms.unsqueeze(-1)
        n = ms.sum(-1).long()
        return self.rho(e.sum(-2) + self.card(n))


class SetDecoder(nn.Module):
    """Per-rank elements from [proj(feature), q_r]: the state is projected once, so the
    per-element work stays small."""

    def __init__(self, inp: int, features: int, max_n: int, hidden: int = 64):
        super().__init__()
        self.max_n, self.features = max_n, features
        self.card = MLP(inp, max_n + 1, 2 * hidden, layers=1)
        self.proj = MLP(inp, hidden, 2 * hidden, layers=1)
        self.queries = nn.Parameter(torch.randn(max_n, 16) * 0.5)
        self.elem = MLP(hidden + 16, features, hidden, layers=2)

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        shape = feat.shape[:-1]
        p = self.proj(feat)
        q = self.queries.expand(*shape, self.max_n, 16)
        f = p.unsqueeze(-2).expand(*shape, self.max_n, p.shape[-1])
        return self.card(feat), self.elem(torch.cat([f, q], -1))

    @staticmethod
    def loss(card_logits, elems, x, mask, key_fn) -> tuple[torch.Tensor, torch.Tensor]:
        """Cardinality cross-entropy and masked squared error against the canonical order;
        both (...,) per sample."""
        mask = (mask > 0.5).to(x.dtype)
        xs, ms = canonical_order(x, mask, key_fn)
        n = ms.sum(-1).long()
        ce = F.cross_entropy(card_logits.reshape(-1, card_logits.shape[-1]), n.reshape(-1),
                             reduction="none").reshape(n.shape)
        se = ((elems - xs) ** 2).sum(-1) * ms
        return ce, se.sum(-1)

    @staticmethod
    def decode(card_logits, elems) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted elements and mask (first n ranks, n the most likely cardinality)."""
        n = card_logits.argmax(-1)
        ranks = torch.arange(elems.shape[-2], device=elems.device)
        return elems, (ranks < n.unsqueeze(-1)).to(elems.dtype)
