"""A sampling setting's name, parsed once: what it samples, how many goals, whether it needs one.

Every layer reads settings (the CLI and the gateway validate them, the simulator asks whether
a run needs the world model, the planner service whether to wait for a goal), so the parser
lives in the core and imports nothing but the standard library. The sampling itself is
`l2s.planner.sampling`; the table of settings is in docs/planner.md ("Settings").

- `B<n>` (n >= 1): uniform sampling of the action domain with exactly n goals;
- `random`: one goal drawn uniformly per cycle;
- `RL`, `RL<k>` (k <= 6): the agent's goal plus a (2k+1)^3 neighbourhood around it;
- `RLA`, `RLA<k>` (adaptive, k = 3 unless given, 1 <= k <= 6): the agent's goal alone first,
  then the neighbourhood widened layer by layer (RL1, RL2, ... RL<k>) only while no
  candidate is feasible, before any uniform fallback.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

MAX_UNIFORM_GOALS = 20000
MAX_NEIGHBOURHOOD_LAYERS = 6
DEFAULT_ADAPTIVE_LAYERS = 3
_SETTING = re.compile(r"^(?:B(?P<n>[1-9]\d*)|RLA(?P<a>\d*)|RL(?P<k>\d*)|(?P<random>random))$")


class SettingError(ValueError):
    """An unknown sampling setting name."""


@dataclass(frozen=True)
class Setting:
    """A parsed setting. kind: uniform | random | neighbourhood | adaptive; size: the uniform
    goal count, the neighbourhood's layers (adaptive: the most it widens to), or 1 for
    random."""

    name: str
    kind: str
    size: int

    @property
    def needs_goal(self) -> bool:
        """Whether each cycle needs the agent's goal proposal (the RL settings)."""
        return self.kind in ("neighbourhood", "adaptive")

    @property
    def candidates(self) -> int:
        """Candidate goals per cycle (adaptive: the most, when it widens to its last layer)."""
        return (2 * self.size + 1) ** 3 if self.needs_goal else self.size


@lru_cache(maxsize=256)
def parse_setting(name: str) -> Setting:
    """'B800' -> uniform, 800; 'RL2' -> neighbourhood, 2; 'random' -> random, 1."""
    m = _SETTING.match(name or "") if isinstance(name, str) else None
    if not m:
        raise SettingError(f"unknown setting {name!r}: use B<n> (e.g. B800, B125), "
                           "random, RL, RL1, RL2, RL3 or RLA (adaptive)")
    if m.group("n"):
        n = int(m.group("n"))
        if n > MAX_UNIFORM_GOALS:
            raise SettingError(f"setting {name!r}: at most {MAX_UNIFORM_GOALS} candidates")
        return Setting(name, "uniform", n)
    if m.group("random"):
        return Setting(name, "random", 1)
    if m.group("a") is not None:
        k = int(m.group("a") or DEFAULT_ADAPTIVE_LAYERS)
        if not 1 <= k <= MAX_NEIGHBOURHOOD_LAYERS:
            raise SettingError(f"setting {name!r}: an adaptive setting widens to 1 to "
                               f"{MAX_NEIGHBOURHOOD_LAYERS} layers")
        return Setting(name, "adaptive", k)
    k = int(m.group("k") or 0)
    if k > MAX_NEIGHBOURHOOD_LAYERS:
        raise SettingError(f"setting {name!r}: at most {MAX_NEIGHBOURHOOD_LAYERS} "
                           "neighbourhood layers")
    return Setting(name, "neighbourhood", k)


def needs_goal(name: str) -> bool:
    """Whether the setting `name` plans around the agent's goal; SettingError if unknown."""
    return parse_setting(name).needs_goal
