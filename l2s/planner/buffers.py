"""Layout of the per-candidate, per-step buffer that generation fills and the checks read.

One (F, N, T) float array instead of a dict of arrays: the compiled stages pass a single
buffer, and each field is a contiguous (N, T) slab.
"""
from __future__ import annotations

import os

import numba

FIELDS = ("s", "s_dot", "d", "x", "y", "cos", "sin", "v", "a_lon", "a_lat", "kappa",
          "one_m_kd", "kappa_ref", "cos_rel", "sin_rel")
(S, SD, D, X, Y, COS, SIN, V, ALON, ALAT, KAPPA, OMKD, KREF, CREL, SREL) = range(len(FIELDS))
TERMS_FROM_GENERATION = ("jerk_lat", "jerk_lon", "speed", "offset")


PARALLEL_MIN_CANDIDATES = 200


def pick(serial, parallel, n: int):
    """The parallel variant pays a thread wake-up; it only wins for larger candidate sets and
    when numba may use more than one thread (NUMBA_NUM_THREADS / L2S_PLANNER_THREADS)."""
    return parallel if n >= PARALLEL_MIN_CANDIDATES and numba.get_num_threads() > 1 else serial


def set_planner_threads(n: int | None = None) -> int:
    """Threads for the parallel kernels: `n`, else $L2S_PLANNER_THREADS, else all cores.
    Several busy processes on one small machine should each use 1 (numba's pool spins).
    Called by each entry point at start-up (services, the command line, training), never on
    import; numba's setting is per thread, so call it from the thread that plans."""
    if n is None:
        raw = os.environ.get("L2S_PLANNER_THREADS", "").strip()   # services check it properly
        n = (int(raw) if raw.isdigit() else 0) or numba.config.NUMBA_NUM_THREADS
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n
