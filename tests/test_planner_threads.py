"""The planner's thread count is set by each entry point at start-up, never by an import:
serial everywhere (services, the command line, evaluation) unless $L2S_PLANNER_THREADS asks
for more, and then on numba's non-spinning `workqueue` layer (docs/planner.md, "Threads").
Checked in a fresh interpreter that may use two threads, with the count read inside
Planner.plan."""
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PROBE = """
import contextlib, io, json, os, sys
import numba
import l2s.planner.planner as P
from l2s.cli import main

import numba.np.ufunc.parallel as pool

report = {"after_import": pool._is_initialized}    # asking for the count would start the pool
seen = []
plan = P.Planner.plan
P.Planner.plan = lambda self, *a, **k: seen.append(numba.get_num_threads()) or plan(self, *a, **k)


def cli(name, *argv):
    seen.clear()
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(list(argv)) == 0
    report[name] = sorted(set(seen))


def service(key, name):
    import importlib

    module = importlib.import_module(f"services.{name}.service")
    module.run_service = lambda _name, _build, prepare: prepare()   # settings only, no bus
    module.main()
    report[key] = numba.get_num_threads()


cli("plan", "plan", "--setting", "B125")
cli("eval", "eval", "--setting", "B125", "--scenario", "test:0:1", "--quiet")
service("planner", "planner")
service("simulator", "simulator")
os.environ["L2S_PLANNER_THREADS"] = "2"
service("planner_env_2", "planner")
service("simulator_env_2", "simulator")
cli("plan_env_2", "plan", "--setting", "B800")
report["layer"] = numba.threading_layer()
print(json.dumps(report))
"""


def probe(**env) -> dict:
    full = {k: v for k, v in os.environ.items() if k != "L2S_PLANNER_THREADS"}
    full.update(NUMBA_NUM_THREADS="2", PYTHONPATH=str(REPO), **env)
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, env=full,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


def test_imports_leave_the_thread_count_and_entry_points_set_it():
    report = probe()
    assert report["after_import"] is False        # an import starts no thread pool
    assert report["plan"] == [1] and report["eval"] == [1]     # the command line: serial
    assert report["planner"] == 1 and report["simulator"] == 1  # services: serial
    assert report["planner_env_2"] == 2 and report["simulator_env_2"] == 2   # opted in
    assert report["plan_env_2"] == [2]
    assert report["layer"] == "workqueue"        # more threads sleep instead of spinning
