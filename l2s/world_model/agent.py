"""Actor and critic trained only on imagined rollouts of the world model.

- Actor: bounded continuous 3-D action u in [-1, 1]^3 (mapped affinely to the paper's goal
  domain by l2s.core.action.from_unit): a Normal with mean tanh(.) and std in [0.05, 1], samples
  clipped with a straight-through gradient. Gradients come from backpropagating the
  normalised lambda-returns through the learned dynamics (continuous actions, as in
  DreamerV1/V2), plus an entropy bonus.
- Critic: a distribution over returns (two-hot, symlog bins), regressed on lambda-returns,
  regularised towards a slow EMA copy of itself.
- Returns are normalised by max(1, S), S an EMA of the 95th - 5th percentile range.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from l2s.world_model.config import WMConfig
from l2s.world_model.model import WorldModel
from l2s.world_model.nets import MLP, TwoHot
from l2s.world_model.rssm import RSSM

# initial mean action in unit space: d = 0 m, s_dot ~ 10.5 m/s, tau ~ 1.44 s (smooth, mostly
# feasible goals from the first episode on; a prior, not a demonstration)
INIT_MEAN = np.array([0.0, 0.4, 0.9])


class Actor(nn.Module):
    def __init__(self, cfg: WMConfig, feat: int, action: int = 3):
        super().__init__()
        self.cfg = cfg
        self.net = MLP(feat, 2 * action, cfg.hidden, layers=2)
        with torch.no_grad():
            self.net.head.weight.mul_(0.1)
            self.net.head.bias.zero_()
            self.net.head.bias[:action] = torch.as_tensor(np.arctanh(INIT_MEAN), dtype=torch.float32)

    def dist(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, sd = self.net(feat).chunk(2, -1)
        c = self.cfg
        # starts near std 0.16: wide exploration proposes mostly infeasible goals here
        std = (c.action_std_max - c.action_std_min) * torch.sigmoid(sd - 2.0) + c.action_std_min
        return torch.tanh(mu), std

    def sample(self, feat: torch.Tensor) -> torch.Tensor:
        mean, std = self.dist(feat)
        a = mean + std * torch.randn_like(mean)
        return a + (a.clamp(-1.0, 1.0) - a).detach()

    def mode(self, feat: torch.Tensor) -> torch.Tensor:
        return self.dist(feat)[0]

    @staticmethod
    def entropy(std: torch.Tensor) -> torch.Tensor:
        return (0.5 * np.log(2 * np.pi * np.e) + torch.log(std)).sum(-1)


class ActorCritic(nn.Module):
    def __init__(self, cfg: WMConfig, feat: int):
        super().__init__()
        self.cfg = cfg
        self.actor = Actor(cfg, feat)
        self.critic = MLP(feat, 63, cfg.hidden, layers=2, zero_out=True)
        self.slow_critic = copy.deepcopy(self.critic)
        for p in self.slow_critic.parameters():
            p.requires_grad_(False)
        self.twohot = TwoHot(63)
        self.register_buffer("ret_scale", torch.ones(()))

    def to(self, *args, **kwargs):
        out = super().to(*args, **kwargs)
        self.twohot.to(next(self.parameters()).device)
        return out

    def value(self, feat: torch.Tensor, slow: bool = False) -> torch.Tensor:
        return self.twohot.decode((self.slow_critic if slow else self.critic)(feat))

    def imagine(self, wm: WorldModel, start: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Roll the prior forward `horizon` steps with the actor from flattened start states."""
        state = {k: v.reshape(-1, v.shape[-1]) for k, v in start.items() if k in ("h", "z")}
        feats, entropies = [RSSM.feat(state)], []
        for _ in range(self.cfg.horizon):
            feat = feats[-1]
            mean, std = self.actor.dist(feat.detach())
            a = mean + std * torch.randn_like(mean)
            a = a + (a.clamp(-1.0, 1.0) - a).detach()
            entropies.append(Actor.entropy(std))
            state = wm.rssm.img_step(state, a)
            feats.append(RSSM.feat(state))
        return {"feat": torch.stack(feats, 0), "entropy": torch.stack(entropies, 0)}

    def lambda_returns(self, reward, cont, value) -> torch.Tensor:
        """reward, cont: (H, N) for states 1..H; value: (H+1, N) for states 0..H."""
        g, lam = self.cfg.gamma, self.cfg.lam
        out = [value[-1]]
        for t in reversed(range(reward.shape[0])):
            out.append(reward[t] + g * cont[t] * ((1 - lam) * value[t + 1] + lam * out[-1]))
        return torch.stack(out[::-1][:-1], 0)        # (H, N) for states 0..H-1

    def losses(self, wm: WorldModel, start: dict[str, torch.Tensor], first_cont: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, dict]:
        cfg = self.cfg
        flat = {k: v.reshape(-1, v.shape[-1]) for k, v in start.items() if k in ("h", "z")}
        first_cont = first_cont.reshape(-1)
        if cfg.imag_starts and flat["h"].shape[0] > cfg.imag_starts:
            pick = torch.randperm(flat["h"].shape[0], device=flat["h"].device)[:cfg.imag_starts]
            flat = {k: v[pick] for k, v in flat.items()}
            first_cont = first_cont[pick]
        traj = self.imagine(wm, flat)
        feat = traj["feat"]                                    # (H+1, N, F)
        reward = wm.twohot.decode(wm.reward(feat[1:]))
        cont = torch.sigmoid(wm.cont(feat[1:]).squeeze(-1))
        value = self.value(feat)
        ret = self.lambda_returns(reward, cont, value)
        with torch.no_grad():
            disc = torch.cat([first_cont.reshape(1, -1), cfg.gamma * cont[:-1]], 0)
            weight = torch.cumprod(disc, 0)
            lo, hi = torch.quantile(ret.detach().flatten(), torch.tensor([0.05, 0.95], device=ret.device))
            self.ret_scale.mul_(cfg.return_ema).add_((1 - cfg.return_ema) * (hi - lo))
            scale = torch.clamp(self.ret_scale, min=1.0)
        actor_loss = -(weight * (ret / scale + cfg.entropy * traj["entropy"])).mean()
        # critic on detached imagined states and returns
        f = feat[:-1].detach()
        logits = self.critic(f)
        target = ret.detach()
        slow = self.value(f, slow=True).detach()
        critic_loss = (weight * (self.twohot.loss(logits, target)
                                 + cfg.slow_critic_reg * self.twohot.loss(logits, slow))).mean()
        metrics = {"actor_loss": float(actor_loss.detach()), "critic_loss": float(critic_loss.detach()),
                   "imag_return": float(ret[0].detach().mean()),
                   "imag_reward": float(reward.detach().mean()),
                   "ret_scale": float(torch.as_tensor(scale).detach()),
                   "entropy": float(traj["entropy"].detach().mean())}
        return actor_loss, critic_loss, metrics

    def update_slow(self) -> None:
        d = self.cfg.slow_critic_decay
        with torch.no_grad():
            for s, p in zip(self.slow_critic.parameters(), self.critic.parameters()):
                s.mul_(d).add_((1 - d) * p)
