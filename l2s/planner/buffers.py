"""Layout of the per-candidate, per-step buffer that generation fills and the checks read.

One (F, N, T) float array instead of a dict of arrays: the compiled stages pass a single
buffer, and each field is a contiguous (N, T) slab.
"""
from __future__ import annotations

import hashlib
import os
import threading

import numba
import numpy as np

# what the stages after generation read (the checks, the screen, the footprint, a viewer's
# candidates): s_dot and the accelerations are not kept, since the generation kernel checks
# the car's limits as it computes them (a B800 buffer 3.0 -> 2.4 MB, written every cycle)
FIELDS = ("s", "d", "x", "y", "cos", "sin", "v", "kappa", "one_m_kd", "kappa_ref", "cos_rel",
          "sin_rel")
(S, D, X, Y, COS, SIN, V, KAPPA, OMKD, KREF, CREL, SREL) = range(len(FIELDS))
TERMS_FROM_GENERATION = ("jerk_lat", "jerk_lon", "speed", "offset")


PARALLEL_MIN_CANDIDATES = 200


class Scratch:
    """Candidate buffers kept from one planning cycle to the next, per thread.

    Why: a B800 cycle's buffer is 2.4 MB (12 fields x 800 candidates x 31 steps), written
    once and read a few times within the cycle. Allocated fresh every cycle, its pages are
    new to the cache (and to the process, where the allocator hands large blocks back) each
    time; kept, the same memory is written again. Nothing in it is read before it is
    written, so decisions cannot depend on what a cycle left there. One cycle may hold
    several goal sets at once (its own, the uniform fallback's, the braking answer's), so
    each `take` within a cycle (between `start` and `finish`) gets its own buffer; buffers of one
    shape are reused in the order they were taken. Per thread: a planner shared by threads
    never hands one buffer to two cycles."""

    def __init__(self):
        self._local = threading.local()

    def __getstate__(self) -> dict:
        return {}                       # buffers are scratch: a copy starts without them

    def __setstate__(self, state: dict) -> None:
        self._local = threading.local()

    def start(self) -> None:
        """A cycle begins: every kept buffer may be taken again. A cycle started inside
        another one (on the same thread) shares the outer cycle's count, so it never gets a
        buffer the outer cycle holds."""
        local = self._local
        if not hasattr(local, "pool"):
            local.pool = {}
        local.depth = getattr(local, "depth", 0) + 1
        if local.depth == 1:
            local.used = {}

    def finish(self) -> None:
        """The cycle ended: once the outermost one has, takes outside a cycle get fresh
        buffers again (what they hold stays theirs)."""
        self._local.depth = max(getattr(self._local, "depth", 1) - 1, 0)

    def take(self, n: int, steps: int) -> np.ndarray:
        """An uninitialised (F, n, steps) float buffer that no other take of this cycle has;
        outside a cycle (between `finish` and `start`) a new one."""
        local = self._local
        if not getattr(local, "depth", 0):
            return np.empty((len(FIELDS), n, steps))
        key = (int(n), int(steps))
        kept = local.pool.setdefault(key, [])
        i = local.used.get(key, 0)
        local.used[key] = i + 1
        if i == len(kept):
            kept.append(np.empty((len(FIELDS), key[0], key[1])))
        return kept[i]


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


def kernel_stamp(*modules) -> tuple[int, ...]:
    """What a module's kernels are compiled with and numba's cache does not check: a digest
    of the source of each of `modules` (this one, for FIELDS's rows; l2s.core.geometry's
    lookups and l2s.core.boxes's box tests, inlined or linked into the kernels that call
    them; l2s.core.outcomes's class codes). A module keeps it as a global (`_STAMP`) and
    compiles a function that returns it (`_layout`), so a cached kernel carries the stamp it
    was built with; `refresh_if_stale` compares the two at import. Any edit of such a source
    counts (a docstring's too): the kernels then compile once more than they must."""
    digests = []
    for module in modules:
        with open(module.__file__, "rb") as f:
            digests.append(int(hashlib.sha1(f.read()).hexdigest()[:15], 16))
    return tuple(digests)


def refresh_if_stale(namespace: dict, layout, expected: tuple[int, ...]) -> bool:
    """Empty the numba caches of a module's kernels where they were compiled with another
    stamp than `expected` (`kernel_stamp`); True if it did. Called once at the import of each
    module whose kernels read the buffer or call another module's compiled functions
    (`namespace`: its globals; `layout`: its compiled function that returns the stamp).

    Why: numba compiles the field indices into a kernel as constants, and the code of the
    compiled functions it calls into its own machine code, and checks a cached kernel only
    against its own source file. A change to FIELDS that leaves checks.py as it is (a pull
    that edits buffers.py and generation.py) would load checks.py's kernels with the old
    indices: every candidate of every cycle read as invalid, silently; a change to
    geometry's `lerp_row` would keep running the old one inside generation's kernels.
    Emptied, the caches compile afresh at the kernels' first call (none has run at import);
    `layout` is compiled again at once, so that its cache holds the stamp they are built
    with (left empty, a later process would compile it with the current stamp, agree, and
    keep kernels compiled with the one before: tried). Not covered: a process started before
    the change that compiles a kernel for the first time after it saves that kernel with the
    old code (restart the services after a pull that changes a stamp)."""
    if tuple(layout()) == tuple(expected):
        return False
    module = namespace.get("__name__")
    for obj in list(namespace.values()):
        # the module's own kernels; another module's (imported here) answer to their own
        # source and stamp, and may hold a `_layout` of their own
        if isinstance(obj, numba.core.dispatcher.Dispatcher) and \
                getattr(obj.py_func, "__module__", None) == module:
            obj._cache.flush()
    layout.recompile()
    return True
