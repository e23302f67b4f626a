"""World model and agent hyperparameters, recorded in every checkpoint.

The config checks itself on construction (`l2s train --set`, a resumed run's config.json, a
checkpoint): sizes and counts are integers >= 1 (prefill >= 0), rates finite numbers >= 0,
discounts and decays in [0, 1]; a number given for a float field becomes a float.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

UNIT_INTERVAL = frozenset({"gamma", "lam", "slow_critic_decay", "return_ema", "unimix"})
MAY_BE_ZERO = frozenset({"prefill"})       # integers that may be 0 (no random-policy phase)


class ConfigError(ValueError):
    """A WMConfig value of the wrong type or range; names the field and the reason."""

    def __init__(self, field: str | None, reason: str):
        super().__init__(f"{field}: {reason}" if field else reason)
        self.field, self.reason = field, reason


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

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _checked(f.name, getattr(self, f.name), f.default))

    def with_overrides(self, overrides: dict) -> "WMConfig":
        """This config with some fields replaced; unknown names are an error, not ignored."""
        unknown = set(overrides) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(None, f"unknown setting(s) {sorted(unknown)}")
        return replace(self, **overrides)

    def to_dict(self) -> dict:
        return asdict(self)


def _checked(name: str, value, default):
    """`value` for the field `name`, of its default's type and in its range."""
    if isinstance(default, bool) or isinstance(value, bool):
        if not (isinstance(default, bool) and isinstance(value, bool)):
            raise ConfigError(name, f"expected {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, int):
        if not isinstance(value, int):
            raise ConfigError(name, f"expected an integer, got {value!r}")
        minimum = 0 if name in MAY_BE_ZERO else 1
        if value < minimum:
            raise ConfigError(name, f"must be >= {minimum}, got {value}")
        return value
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ConfigError(name, f"expected a finite number >= 0, got {value!r}")
    if name in UNIT_INTERVAL and value > 1:
        raise ConfigError(name, f"must be in [0, 1], got {value}")
    return float(value)
