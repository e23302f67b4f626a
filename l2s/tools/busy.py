"""Busy processes for the `--busy N` benchmarks: the same measurement idle and with the cores
taken by other work, in one run.

Each busy process is a plain Python spin loop in its own interpreter, so it competes for a
core exactly as another user's job would. They are bounded twice: the bench stops them
(SIGKILL) when its measurement ends, and each one also exits by itself after `max_s`
seconds, so a bench that is killed leaves nothing spinning for long.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time

SPIN = "import time\nend = time.monotonic() + {max_s}\nwhile time.monotonic() < end:\n    pass\n"


@contextlib.contextmanager
def busy(n: int, max_s: float = 600.0):
    """`n` spinning processes for the duration of the block (none when n is 0)."""
    procs = [subprocess.Popen([sys.executable, "-c", SPIN.format(max_s=float(max_s))],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(max(0, int(n)))]
    try:
        if procs:
            time.sleep(0.3)              # let them get going before the measurement starts
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (recorded beside every number the benches report,
    since a shared machine's other work changes them)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def ratio(busy_value: float, idle_value: float) -> float | None:
    return round(busy_value / idle_value, 2) if idle_value else None
