"""Busy processes for the `--busy N` benchmarks: the same measurement idle and with the cores
taken by other work, in one run.

Each busy process is a plain Python spin loop in its own interpreter, so it competes for a
core as another user's job would. They are bounded twice: the bench kills them when its
measurement ends, and each also exits by itself after `max_s` seconds, so a bench that is
itself killed leaves nothing spinning for long. Between the busy blocks they are stopped
(SIGSTOP), so idle and busy blocks can alternate: on a shared machine whose other load
changes from minute to minute, interleaved blocks see the same background, and the ratio
of the two medians measures the busy processes, not the minute. Each runs in a session of
its own, as another user's job (another terminal, another service) does: with the kernel's
autogroup scheduling (on by default, /proc/sys/kernel/sched_autogroup_enabled) CPU time is
shared between sessions first, so children of the bench's own session would compete only
with the bench and be an unrealistically harsh load.

`python -m l2s.tools.busy N [--max-s S]` starts N such processes and keeps them spinning until
it is stopped (Ctrl-C, SIGTERM) or S seconds have passed: the load that `make test` was run
under for issue 9's "three times in a row with two busy processes".
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

SPIN = "import time\nend = time.monotonic() + {max_s}\nwhile time.monotonic() < end:\n    pass\n"


class Busy:
    def __init__(self, n: int, max_s: float = 900.0):
        self.n, self.max_s = max(0, int(n)), float(max_s)
        self.procs: list[subprocess.Popen] = []
        self.running = False

    def __enter__(self) -> "Busy":
        self.procs = [subprocess.Popen([sys.executable, "-c", SPIN.format(max_s=self.max_s)],
                                       stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL, start_new_session=True)
                      for _ in range(self.n)]
        self.running = True
        self.pause()
        return self

    def _signal(self, sig) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(sig)

    def pause(self) -> None:
        if self.running:
            self._signal(signal.SIGSTOP)
            self.running = False

    def resume(self) -> None:
        """Busy from here on (a moment for the spinners to be scheduled first)."""
        if not self.running and self.procs:
            self._signal(signal.SIGCONT)
            self.running = True
            time.sleep(0.05)

    def __exit__(self, *_exc) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()                 # SIGKILL works on a stopped process too
            p.wait()
        self.procs = []


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, recorded beside every number the benches report
    (a shared machine's other work changes them)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def ratio(busy_value: float, idle_value: float) -> float | None:
    return round(busy_value / idle_value, 2) if idle_value else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m l2s.tools.busy",
                                 description="keep N spinning processes running (other work)")
    ap.add_argument("n", type=int, help="busy processes")
    ap.add_argument("--max-s", type=float, default=7200.0,
                    help="each exits by itself after this many seconds (default 7200)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.max_s <= 0:
        ap.error("n must be at least 1 and --max-s positive")
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    with Busy(args.n, args.max_s) as busy:
        busy.resume()
        print(f"{args.n} busy processes: {[p.pid for p in busy.procs]}", flush=True)
        try:
            while not stop and any(p.poll() is None for p in busy.procs):
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
