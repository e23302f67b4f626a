"""World model and agent hyperparameters, recorded in every checkpoint."""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class WMConfig:
    # model sizes (small on purpose: trains on 2 CPU cores)
    hidden: int = 128            # MLP width
    deter: int = 128             # GRU state h
    stoch: int = 8               # categorical variables in z
    classes: int = 8             # classes per variable
    set_embed: int = 64          # size of each set embedding
    unimix: float = 0.01
    # world-model loss (DreamerV3)
    beta_pred: float = 1.0
    beta_dyn: float = 0.5
    beta_rep: float = 0.1
    free_nats: float = 1.0
    # actor-critic
    horizon: int = 15            # imagination steps
    imag_starts: int = 256       # posterior states (of batch x seq) imagination starts from
    gamma: float = 0.99          # decisions every 0.1 s: effective horizon ~10 s (docs)
    lam: float = 0.95
    entropy: float = 3e-4
    slow_critic_decay: float = 0.98
    slow_critic_reg: float = 1.0
    return_ema: float = 0.99
    action_std_min: float = 0.05
    action_std_max: float = 1.0
    # optimisation
    lr_model: float = 4e-4
    lr_actor: float = 8e-5
    lr_critic: float = 8e-5
    grad_clip: float = 100.0
    batch: int = 32
    seq: int = 16
    # data collection
    envs: int = 16
    scenario_pool: int = 3000    # train-suite scenarios generated once, sampled per episode
    train_ratio: float = 32.0    # replayed steps per environment step
    replay_capacity: int = 250_000
    prefill: int = 5000          # random-policy steps before the first update

    def to_dict(self) -> dict:
        return asdict(self)
