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
    """Threads for the parallel kernels: `n`, else $L2S_PLANNER_THREADS, else 1 (serial).

    Serial by default everywhere (command line, services, evaluation, training): on a machine
    whose cores are taken, numba's default OpenMP pool spins while it waits and a cycle took
    9-24 ms instead of 1.6 ms serial (docs/planner.md, "Threads"). More threads are opt-in;
    the pool runs on numba's `workqueue` layer, whose workers sleep instead of spinning
    (unless $NUMBA_THREADING_LAYER chooses one). Called by each entry point at start-up,
    never on import; numba's setting is per thread, so call it from the thread that plans."""
    if n is None:
        raw = os.environ.get("L2S_PLANNER_THREADS", "").strip()   # services check it properly
        n = int(raw) if raw.isdigit() and int(raw) > 0 else 1
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    if not os.environ.get("NUMBA_THREADING_LAYER"):
        # read once, when the first parallel kernel starts the pool (one may run with one
        # thread before a later call asks for more): choose before any of them
        numba.config.THREADING_LAYER = "workqueue"
    numba.set_num_threads(n)
    return n


def threading_layer() -> str:
    """The layer numba's pool runs on (the configured one before the first parallel call)."""
    try:
        return numba.threading_layer()
    except ValueError:
        return f"{numba.config.THREADING_LAYER} (not started)"
