"""The goal state g = (d, s_dot, tau): the agent's action and the planner's sample.

Domains from the paper's table "Domains of the goal state"; terminal lateral velocity and
terminal accelerations are fixed at 0 and therefore not part of g.
"""
from __future__ import annotations

import numpy as np

ACTION_NAMES = ("d", "s_dot", "tau")
ACTION_UNITS = ("m", "m/s", "s")
ACTION_LOW = np.array([-5.0, 0.0, 0.3])
ACTION_HIGH = np.array([5.0, 15.0, 1.5])


class ActionError(ValueError):
    """A goal outside the action domain or of the wrong shape."""


def validate_goal(goal, tol: float = 1e-9) -> np.ndarray:
    """Return g as a float array of shape (3,) in the paper's domain, or raise ActionError
    naming the field (`ActionDomain.validate` on `PAPER_DOMAIN`)."""
    return PAPER_DOMAIN.validate(goal, tol)


def to_unit(goal) -> np.ndarray:
    """Affine map of g from the domain to [-1, 1]^3 (what the actor outputs)."""
    return 2.0 * (np.asarray(goal, float) - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW) - 1.0


def from_unit(u) -> np.ndarray:
    """Affine map of [-1, 1]^3 onto the action domain (clipped)."""
    u = np.clip(np.asarray(u, float), -1.0, 1.0)
    return ACTION_LOW + 0.5 * (u + 1.0) * (ACTION_HIGH - ACTION_LOW)


class ActionDomain:
    """The box of goal states (low, high), each (d, s_dot, tau), that one cycle samples from.

    The paper's fixed [-5, 5] m x [0, 15] m/s x [0.3, 1.5] s (`PAPER_DOMAIN`) is the default
    and the only domain of the synthetic suite. A CommonRoad run gets a domain that follows
    its scenario (`l2s.sim.envelope.scenario_domain`): real roads are narrower than 10 m,
    highways are faster than 15 m/s and slow starts need longer manoeuvres.

    The unit map (`to_unit` / `from_unit`, what an actor's tanh output means) keeps the
    reference line where it is: u_d in [-1, 0] covers [low_d, 0] and [0, 1] covers
    [0, high_d] (linear on each side), so u_d = 0 is the lane centre in every domain; s_dot
    and tau are linear. On the paper's symmetric domain this is the plain affine map.
    `map_proposal` carries a goal given in the paper's domain (what the shipped agent was
    trained to output) into this one through the unit cube."""

    __slots__ = ("low", "high")

    def __init__(self, low, high):
        low, high = np.array(low, dtype=float), np.array(high, dtype=float)
        if low.shape != (3,) or high.shape != (3,):
            raise ActionError(f"action domain bounds must be (d, s_dot, tau), got shapes "
                              f"{low.shape} and {high.shape}")
        for k, name in enumerate(ACTION_NAMES):
            if not (np.isfinite(low[k]) and np.isfinite(high[k]) and low[k] <= high[k]):
                raise ActionError(f"action domain {name}: need finite low <= high, got "
                                  f"[{low[k]:g}, {high[k]:g}]")
        if not low[0] <= 0.0 <= high[0]:
            raise ActionError(f"action domain d must contain the reference line 0, got "
                              f"[{low[0]:g}, {high[0]:g}]")
        if low[1] < 0.0 or low[2] <= 0.0:
            raise ActionError(f"action domain needs s_dot >= 0 and tau > 0, got low "
                              f"s_dot={low[1]:g}, tau={low[2]:g}")
        low.setflags(write=False)
        high.setflags(write=False)
        self.low, self.high = low, high

    def __eq__(self, other) -> bool:
        return (isinstance(other, ActionDomain) and self.low.tolist() == other.low.tolist()
                and self.high.tolist() == other.high.tolist())

    def __hash__(self) -> int:
        return hash((tuple(self.low), tuple(self.high)))

    def __repr__(self) -> str:
        return f"ActionDomain(low={self.low.tolist()}, high={self.high.tolist()})"

    @property
    def is_paper(self) -> bool:
        return self.low.tolist() == _PAPER_LOW and self.high.tolist() == _PAPER_HIGH

    def as_array(self) -> np.ndarray:
        """(2, 3): [low, high] (what the observation message carries)."""
        return np.stack([self.low, self.high])

    @classmethod
    def from_array(cls, a) -> "ActionDomain":
        a = np.asarray(a, dtype=float)
        if a.shape != (2, 3):
            raise ActionError(f"action domain must be [[d, s_dot, tau] low, [...] high], got "
                              f"shape {a.shape}")
        return cls(a[0], a[1])

    def clip(self, goals) -> np.ndarray:
        g = np.asarray(goals, dtype=float)
        if g.shape == (3,):    # one goal (every RL cycle): Python floats, a tenth of np.clip
            return np.array(_clip_point(g.tolist(), self.low.tolist(), self.high.tolist()))
        return np.clip(g, self.low, self.high)

    def validate(self, goal, tol: float = 1e-9) -> np.ndarray:
        """g as a float array (3,) inside this domain, or ActionError naming the field."""
        g = np.asarray(goal, dtype=float)
        if g.shape != (3,):
            raise ActionError(f"goal must be (d, s_dot, tau), got shape {g.shape}")
        v, lo, hi = g.tolist(), self.low.tolist(), self.high.tolist()
        if (lo[0] - tol <= v[0] <= hi[0] + tol and lo[1] - tol <= v[1] <= hi[1] + tol
                and lo[2] - tol <= v[2] <= hi[2] + tol):          # (NaN fails the test)
            return np.array(_clip_point(v, lo, hi))
        for k, name in enumerate(ACTION_NAMES):
            lo, hi = self.low[k], self.high[k]
            if not np.isfinite(g[k]):
                raise ActionError(f"goal.{name} must be finite, got {g[k]}")
            if g[k] < lo - tol or g[k] > hi + tol:
                raise ActionError(f"goal.{name}={g[k]:g} outside the action domain "
                                  f"[{lo:g}, {hi:g}] {ACTION_UNITS[k]}")
        return self.clip(g)

    def from_unit(self, u) -> np.ndarray:
        """[-1, 1]^3 (clipped) -> the domain; works on (..., 3)."""
        u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        g = self.low + 0.5 * (u + 1.0) * (self.high - self.low)
        ud = u[..., 0]
        g[..., 0] = np.where(ud < 0.0, -ud * self.low[0], ud * self.high[0])
        return g

    def to_unit(self, goal) -> np.ndarray:
        """The inverse of `from_unit` on the domain (a degenerate axis maps to 0)."""
        g = np.asarray(goal, dtype=float)
        span = self.high - self.low
        wide = span > 1e-9
        u = np.where(wide, 2.0 * (g - self.low) / np.where(wide, span, 1.0) - 1.0, 0.0)
        d = g[..., 0]
        lo, hi = self.low[0], self.high[0]
        u[..., 0] = np.where(d < 0.0, -d / lo if lo < -1e-9 else 0.0,
                             d / hi if hi > 1e-9 else 0.0)
        return u

    def map_proposal(self, goal) -> np.ndarray:
        """A goal in the paper's domain (validated there) -> the same unit point here
        (`to_unit` there, `from_unit` here, worked out on one point's floats: it runs every
        RL cycle, and the array forms cost 15 us of a 0.6 ms cycle)."""
        g = validate_goal(goal)
        if self.is_paper:
            return g
        u = _unit_point(g.tolist(), _PAPER_LOW, _PAPER_HIGH)
        return np.array(_from_unit_point(u, self.low.tolist(), self.high.tolist()))


def _clip_point(v: list, lo: list, hi: list) -> list:
    return [min(max(v[0], lo[0]), hi[0]), min(max(v[1], lo[1]), hi[1]),
            min(max(v[2], lo[2]), hi[2])]


def _from_unit_point(u: list, lo: list, hi: list) -> list:
    """`ActionDomain.from_unit` of one point's floats."""
    u = [min(max(uk, -1.0), 1.0) for uk in u]
    g = [lo[k] + 0.5 * (u[k] + 1.0) * (hi[k] - lo[k]) for k in range(3)]
    g[0] = -u[0] * lo[0] if u[0] < 0.0 else u[0] * hi[0]
    return g


def _unit_point(v: list, lo: list, hi: list) -> list:
    """`ActionDomain.to_unit` of one goal's floats."""
    u = []
    for k in range(3):
        span = hi[k] - lo[k]
        u.append(2.0 * (v[k] - lo[k]) / span - 1.0 if span > 1e-9 else 0.0)
    d = v[0]
    if d < 0.0:
        u[0] = -d / lo[0] if lo[0] < -1e-9 else 0.0
    else:
        u[0] = d / hi[0] if hi[0] > 1e-9 else 0.0
    return u


PAPER_DOMAIN = ActionDomain(ACTION_LOW, ACTION_HIGH)
_PAPER_LOW, _PAPER_HIGH = ACTION_LOW.tolist(), ACTION_HIGH.tolist()


# where an agent proposes on a CommonRoad run: the paper's domain (an agent trained on the
# synthetic suite alone) or the scene's (an agent trained on real files); checkpoints record it
AGENT_DOMAINS = ("paper", "scene")
