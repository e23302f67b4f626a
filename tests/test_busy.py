"""`python -m l2s.tools.busy N`: the machine load the suite is run under (issue 9)."""
import os
import signal
import subprocess
import sys
import time


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] not in "ZX"
    except OSError:
        return False


def test_busy_command_spins_until_terminated_and_leaves_nothing_behind():
    proc = subprocess.Popen([sys.executable, "-m", "l2s.tools.busy", "2", "--max-s", "60"],
                            stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()          # printed once both are spinning
        pids = [int(p) for p in line.split("[")[1].rstrip("]\n").split(",")]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        deadline = time.time() + 20            # both burn CPU: their CPU time grows
        start = {p: _cpu(p) for p in pids}
        while time.time() < deadline and not all(_cpu(p) > start[p] for p in pids):
            time.sleep(0.1)
        assert all(_cpu(p) > start[p] for p in pids)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        assert not any(_alive(p) for p in pids)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_busy_command_refuses_a_bad_count():
    r = subprocess.run([sys.executable, "-m", "l2s.tools.busy", "0"], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2 and "n must be at least 1" in r.stderr


def _cpu(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().split(") ")[1].split()
    return int(fields[11]) + int(fields[12])       # utime + stime, clock ticks
