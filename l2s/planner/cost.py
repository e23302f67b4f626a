"""Named cost terms and their weighted sum: comfort (jerk), progress (speed), offset, safety
(clearance); the table with the default weights is in docs/planner.md ("Cost terms").

- jerk_lat, jerk_lon: squared jerk integrated over the whole horizon (zero after tau).
- speed: squared deviation of s_dot from the desired speed, integrated over the horizon.
- offset: squared lateral distance to Gamma, integrated over the horizon.
- clearance: sum over steps and obstacles of ((margin - gap)_+ / margin)^2 dt.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from l2s.planner.buffers import TERMS_FROM_GENERATION
from l2s.planner.config import CostWeights

TERMS = TERMS_FROM_GENERATION + ("clearance",)


def cost_terms(generation_terms: np.ndarray, clearance_penalty: np.ndarray, dt: float
               ) -> dict[str, np.ndarray]:
    """Name the terms: four columns come from generation, clearance from the screening."""
    terms = {name: generation_terms[:, k] for k, name in enumerate(TERMS_FROM_GENERATION)}
    terms["clearance"] = clearance_penalty * dt
    return terms


def cycle_cost(generation_terms: np.ndarray, clearance: np.ndarray, weights: CostWeights
               ) -> np.ndarray:
    """Each candidate's weighted sum of the terms, in TERMS order (generation's four
    columns, then `cost_terms`' clearance), in one compiled pass: five array expressions
    cost 15 us of a 0.5 ms RL2 cycle."""
    out = np.empty(generation_terms.shape[0])
    _weighted_sum(np.ascontiguousarray(generation_terms, dtype=float),
                  np.ascontiguousarray(clearance, dtype=float),
                  np.array([getattr(weights, name) for name in TERMS]), out)
    return out


@njit(cache=True)
def _weighted_sum(gen, clearance, w, out):
    for i in range(gen.shape[0]):
        c = w[0] * gen[i, 0]
        for k in range(1, gen.shape[1]):
            c += w[k] * gen[i, k]
        out[i] = c + w[gen.shape[1]] * clearance[i]
