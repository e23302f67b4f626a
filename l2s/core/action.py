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
    """Return g as a float array of shape (3,), or raise ActionError naming the field."""
    g = np.asarray(goal, dtype=float)
    if g.shape != (3,):
        raise ActionError(f"goal must be (d, s_dot, tau), got shape {g.shape}")
    for k, name in enumerate(ACTION_NAMES):
        lo, hi = ACTION_LOW[k], ACTION_HIGH[k]
        if not np.isfinite(g[k]):
            raise ActionError(f"goal.{name} must be finite, got {g[k]}")
        if g[k] < lo - tol or g[k] > hi + tol:
            raise ActionError(f"goal.{name}={g[k]:g} outside the action domain "
                              f"[{lo:g}, {hi:g}] {ACTION_UNITS[k]}")
    return np.clip(g, ACTION_LOW, ACTION_HIGH)


def to_unit(goal) -> np.ndarray:
    """Affine map of g from the domain to [-1, 1]^3 (what the actor outputs)."""
    return 2.0 * (np.asarray(goal, float) - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW) - 1.0


def from_unit(u) -> np.ndarray:
    """Affine map of [-1, 1]^3 onto the action domain (clipped)."""
    u = np.clip(np.asarray(u, float), -1.0, 1.0)
    return ACTION_LOW + 0.5 * (u + 1.0) * (ACTION_HIGH - ACTION_LOW)
