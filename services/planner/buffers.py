"""Layout of the per-candidate, per-step buffer that generation fills and the checks read.

One (F, N, T) float array instead of a dict of arrays: the compiled stages pass a single
buffer, and each field is a contiguous (N, T) slab.
"""
from __future__ import annotations

import numpy as np
from numba import njit

FIELDS = ("s", "s_dot", "d", "x", "y", "cos", "sin", "v", "a_lon", "a_lat", "kappa",
          "one_m_kd", "kappa_ref", "cos_rel", "sin_rel")
(S, SD, D, X, Y, COS, SIN, V, ALON, ALAT, KAPPA, OMKD, KREF, CREL, SREL) = range(len(FIELDS))
TERMS_FROM_GENERATION = ("jerk_lat", "jerk_lon", "speed", "offset")


def field(buf: np.ndarray, name: str) -> np.ndarray:
    return buf[FIELDS.index(name)]


@njit(cache=True, inline="always")
def clamp_index(u, n):
    """Grid cell and fraction for a continuous grid coordinate u on n cells."""
    if u < 0.0:
        u = 0.0
    elif u > n - 1e-9:
        u = n - 1e-9
    i = int(u)
    return i, u - i


PARALLEL_MIN_CANDIDATES = 200


def pick(serial, parallel, n: int):
    """The parallel variant pays a thread wake-up; it only wins for larger candidate sets."""
    return parallel if n >= PARALLEL_MIN_CANDIDATES else serial
