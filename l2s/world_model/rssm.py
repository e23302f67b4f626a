"""Recurrent state-space model: h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}]), prior p(z_t | h_t),
posterior q(z_t | h_t, e_t); z is `stoch` categoricals of `classes` classes with 1 % unimix
and straight-through samples (DreamerV3)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from l2s.world_model.config import WMConfig
from l2s.world_model.nets import MLP, unimix_logits


class RSSM(nn.Module):
    def __init__(self, cfg: WMConfig, embed: int, action: int = 3):
        super().__init__()
        self.cfg = cfg
        z = cfg.stoch * cfg.classes
        self.inp = MLP(z + action, cfg.hidden, cfg.hidden, layers=1)
        self.gru = nn.GRUCell(cfg.hidden, cfg.deter)
        self.prior_net = MLP(cfg.deter, z, cfg.hidden, layers=1)
        self.post_net = MLP(cfg.deter + embed, z, cfg.hidden, layers=1)

    @property
    def feat_size(self) -> int:
        return self.cfg.deter + self.cfg.stoch * self.cfg.classes

    def initial(self, batch: int, device) -> dict[str, torch.Tensor]:
        c = self.cfg
        return {"h": torch.zeros(batch, c.deter, device=device),
                "z": torch.zeros(batch, c.stoch * c.classes, device=device)}

    def _logits(self, raw: torch.Tensor) -> torch.Tensor:
        c = self.cfg
        return unimix_logits(raw.reshape(*raw.shape[:-1], c.stoch, c.classes), c.unimix)

    def _sample(self, logits: torch.Tensor, sample: bool = True) -> torch.Tensor:
        probs = F.softmax(logits, -1)
        if sample:   # Gumbel-max: one categorical draw per variable, few tensor ops
            u = torch.rand_like(logits).clamp_(1e-10, 1.0)
            idx = (logits - torch.log(-torch.log(u))).argmax(-1)
        else:
            idx = probs.argmax(-1)
        onehot = F.one_hot(idx, logits.shape[-1]).to(probs.dtype)
        st = onehot + probs - probs.detach()            # straight-through gradient
        return st.reshape(*st.shape[:-2], -1)

    def img_step(self, state: dict, action: torch.Tensor, sample: bool = True) -> dict:
        h = self.gru(self.inp(torch.cat([state["z"], action], -1)), state["h"])
        logits = self._logits(self.prior_net(h))
        return {"h": h, "z": self._sample(logits, sample), "logits": logits}

    def obs_step(self, state: dict, action: torch.Tensor, embed: torch.Tensor,
                 is_first: torch.Tensor, sample: bool = True) -> tuple[dict, dict]:
        """One filtering step; episodes that start here begin from the initial state."""
        keep = (1.0 - is_first.float()).unsqueeze(-1)
        state = {"h": state["h"] * keep, "z": state["z"] * keep}
        action = action * keep
        prior = self.img_step(state, action, sample)
        logits = self._logits(self.post_net(torch.cat([prior["h"], embed], -1)))
        post = {"h": prior["h"], "z": self._sample(logits, sample), "logits": logits}
        return post, prior

    def filter_step(self, state: dict, action: torch.Tensor, embed: torch.Tensor,
                    is_first: torch.Tensor) -> dict:
        """Inference-time obs_step: the posterior only (no prior), most likely z."""
        keep = (1.0 - is_first.float()).unsqueeze(-1)
        h = self.gru(self.inp(torch.cat([state["z"] * keep, action * keep], -1)), state["h"] * keep)
        logits = self._logits(self.post_net(torch.cat([h, embed], -1)))
        return {"h": h, "z": self._sample(logits, sample=False), "logits": logits}

    @staticmethod
    def feat(state: dict) -> torch.Tensor:
        return torch.cat([state["h"], state["z"]], -1)

    def kl_losses(self, post_logits, prior_logits) -> tuple[torch.Tensor, torch.Tensor]:
        """Dynamics (train the prior) and representation (regularise the posterior) KLs
        with free bits, summed over the categorical variables."""
        def kl(p_logits, q_logits):
            p = F.softmax(p_logits, -1)
            return (p * (F.log_softmax(p_logits, -1) - F.log_softmax(q_logits, -1))).sum((-1, -2))

        dyn = kl(post_logits.detach(), prior_logits)
        rep = kl(post_logits, prior_logits.detach())
        fb = self.cfg.free_nats
        return torch.clamp(dyn, min=fb), torch.clamp(rep, min=fb)
