"""The world model: encoders (ego MLP + two set autoencoders), RSSM, decoders and heads.

Input sizes come from the observation spec the model is given (`l2s.core.observation_spec`;
the simulator builds its observations to the same spec). Decoders reconstruct the ego vector
and both sets (cardinality and elements) from the model state s = [h, z]; the reward head
is a two-hot symlog regression, the continue head a Bernoulli. The loss is
L = beta_pred L_pred + beta_dyn L_dyn + beta_rep L_rep (DreamerV3, free bits on the KLs).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from l2s.core.observation_spec import ObservationSpec
from l2s.world_model.config import WMConfig
from l2s.world_model.nets import MLP, TwoHot, symlog
from l2s.world_model.rssm import RSSM
from l2s.world_model.sets import SORT_KEYS, SetDecoder, SetEncoder


class WorldModel(nn.Module):
    def __init__(self, cfg: WMConfig, spec: ObservationSpec):
        super().__init__()
        self.cfg, self.spec = cfg, spec
        self.sets = spec.sets()                 # key -> (features, max elements)
        h, ego = cfg.hidden, spec.ego_features
        self.ego_enc = MLP(ego, h, h, layers=2)
        self.set_enc = nn.ModuleDict({k: SetEncoder(f, n, SORT_KEYS[k], 64, cfg.set_embed)
                                      for k, (f, n) in self.sets.items()})
        embed = h + len(self.sets) * cfg.set_embed
        self.rssm = RSSM(cfg, embed)
        feat = self.rssm.feat_size
        self.ego_dec = MLP(feat, ego, h, layers=2)
        self.set_dec = nn.ModuleDict({k: SetDecoder(feat, f, n, 64)
                                      for k, (f, n) in self.sets.items()})
        self.reward = MLP(feat, 63, h, layers=2, zero_out=True)
        self.cont = MLP(feat, 1, h, layers=2)
        self.twohot = TwoHot(63)

    def to(self, *args, **kwargs):
        out = super().to(*args, **kwargs)
        self.twohot.to(next(self.parameters()).device)
        return out

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.ego_enc(symlog(obs["ego"]))]
        for k in self.sets:
            x, m = obs[k], obs[f"{k}_mask"]
            flat_x = x.reshape(-1, *x.shape[-2:])
            flat_m = m.reshape(-1, m.shape[-1])
            parts.append(self.set_enc[k](flat_x, flat_m).reshape(*x.shape[:-2], -1))
        return torch.cat(parts, -1)

    def observe(self, batch: dict[str, torch.Tensor], state: dict | None = None):
        """Filter a (B, T) sequence; returns posterior states (B, T, ...), prior logits."""
        embed = self.encode(batch)
        b, t = embed.shape[:2]
        state = state or self.rssm.initial(b, embed.device)
        posts, priors = [], []
        for i in range(t):
            state, prior = self.rssm.obs_step(state, batch["action"][:, i], embed[:, i],
                                              batch["is_first"][:, i])
            posts.append(state)
            priors.append(prior["logits"])
        stack = {k: torch.stack([p[k] for p in posts], 1) for k in posts[0]}
        return stack, torch.stack(priors, 1)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict, dict]:
        cfg = self.cfg
        post, prior_logits = self.observe(batch)
        feat = RSSM.feat(post)
        terms = {}
        terms["ego"] = ((self.ego_dec(feat) - symlog(batch["ego"])) ** 2).sum(-1)
        for k in self.sets:
            card, elems = self.set_dec[k](feat)
            ce, se = SetDecoder.loss(card, elems, batch[k], batch[f"{k}_mask"], SORT_KEYS[k])
            terms[f"{k}_card"] = ce
            terms[f"{k}_elems"] = se
        terms["reward"] = self.twohot.loss(self.reward(feat), batch["reward"])
        terms["cont"] = F.binary_cross_entropy_with_logits(
            self.cont(feat).squeeze(-1), batch["cont"], reduction="none")
        pred = sum(terms.values())
        dyn, rep = self.rssm.kl_losses(post["logits"], prior_logits)
        total = (cfg.beta_pred * pred + cfg.beta_dyn * dyn + cfg.beta_rep * rep).mean()
        metrics = {f"wm_{k}": float(v.detach().mean()) for k, v in terms.items()}
        metrics.update(wm_dyn=float(dyn.detach().mean()), wm_rep=float(rep.detach().mean()),
                       wm_loss=float(total.detach()))
        return total, {k: v.detach() for k, v in post.items()}, metrics

    def reconstruct(self, feat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Decoded observation (ego in observation units, sets with predicted masks)."""
        from l2s.world_model.nets import symexp

        out = {"ego": symexp(self.ego_dec(feat))}
        for k in self.sets:
            card, elems = self.set_dec[k](feat)
            out[k], out[f"{k}_mask"] = SetDecoder.decode(card, elems)
            out[f"{k}_card_logits"] = card
        return out
