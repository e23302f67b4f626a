"""Named cost terms and their weighted sum: comfort (jerk), progress (speed), offset, safety
(clearance); the table with the default weights is in docs/planner.md ("Cost terms").

- jerk_lat, jerk_lon: squared jerk integrated over the whole horizon (zero after tau).
- speed: squared deviation of s_dot from the desired speed, integrated over the horizon.
- offset: squared lateral distance to Gamma, integrated over the horizon.
- clearance: sum over steps and obstacles of ((margin - gap)_+ / margin)^2 dt.
"""
from __future__ import annotations

import numpy as np

from l2s.planner.buffers import TERMS_FROM_GENERATION
from l2s.planner.config import CostWeights

TERMS = TERMS_FROM_GENERATION + ("clearance",)


def cost_terms(generation_terms: np.ndarray, clearance_penalty: np.ndarray, dt: float
               ) -> dict[str, np.ndarray]:
    """Name the terms: four columns come from generation, clearance from the screening."""
    terms = {name: generation_terms[:, k] for k, name in enumerate(TERMS_FROM_GENERATION)}
    terms["clearance"] = clearance_penalty * dt
    return terms


def total_cost(terms: dict[str, np.ndarray], weights: CostWeights) -> np.ndarray:
    return sum(getattr(weights, name) * terms[name] for name in TERMS)
