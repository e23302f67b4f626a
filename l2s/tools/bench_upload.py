"""`l2s bench upload`: what a CommonRoad upload costs the processes of a running stack.

One local stack (no world model; B125 runs); after a warm-up run of the plain document (the
first upload imports commonroad-io and compiles kernels: not counted), four cases in turn:
the plain document once,
the same document with `extra` static obstacles once, then each three at once. For every
case and process (gateway, simulator, planner) the resident memory is sampled every 20 ms
from POST to the last run's end: `peak_mib` is the highest RSS minus the RSS just before
the case, `held_mib` the RSS after the runs ended minus the same. The document is a
generated scenario exported as CommonRoad XML; the extra obstacles stand in a grid off the
road (they are checked, tabled and judged like any other, but block nothing), so every run
still drives to its end.
"""
from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import httpx

from l2s.core.results import write_json
from l2s.net.stack import Stack

STATIC = ("<staticObstacle id=\"{id}\"><type>parkedVehicle</type><shape><rectangle>"
          "<length>4.5</length><width>1.8</width></rectangle></shape><initialState>"
          "<time><exact>0</exact></time><position><point><x>{x}</x><y>{y}</y></point>"
          "</position><orientation><exact>0.0</exact></orientation><velocity><exact>0.0"
          "</exact></velocity><acceleration><exact>0.0</exact></acceleration><yawRate><exact>"
          "0.0</exact></yawRate><slipAngle><exact>0.0</exact></slipAngle></initialState>"
          "</staticObstacle>\n")
FIRST_ID = 900_000


def documents(extra: int) -> tuple[str, str]:
    """(the plain document, the same with `extra` static obstacles off the road)."""
    from l2s.sim.commonroad_io import export_commonroad
    from l2s.sim.generator import generate_scenario

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plain.xml"
        export_commonroad(generate_scenario("test", 0, 0), str(path))
        plain = path.read_text()
    rows = "".join(STATIC.format(id=FIRST_ID + i, x=-2000.0 - 10.0 * (i % 100),
                                 y=-2000.0 - 10.0 * (i // 100)) for i in range(extra))
    cut = plain.index("<planningProblem")
    return plain, plain[:cut] + rows + plain[cut:]


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


class Sampler:
    """The highest RSS of each process while it runs (a thread sampling every 20 ms)."""

    def __init__(self, pids: dict[str, int]):
        self.pids, self.peak = pids, {k: 0.0 for k in pids}
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        while not self.done.is_set():
            for name, pid in self.pids.items():
                self.peak[name] = max(self.peak[name], rss_mib(pid))
            self.done.wait(0.02)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *_exc):
        self.done.set()
        self.thread.join()


def _case(http: httpx.Client, url: str, pids: dict[str, int], xml: str, copies: int,
          timeout: float) -> dict:
    before = {k: rss_mib(p) for k, p in pids.items()}
    t0 = time.time()
    with Sampler(pids) as sampler:
        ids = []
        for _ in range(copies):
            r = http.post(f"{url}/scenarios", json={"setting": "B125", "scenario": {
                "commonroad_xml": xml, "name": "bench.xml"}}, timeout=120)
            if r.status_code != 202:
                raise RuntimeError(f"upload refused: {r.status_code} {r.text[:300]}")
            ids.append(r.json()["run_id"])
        runs = []
        for rid in ids:
            while True:
                run = http.get(f"{url}/runs/{rid}", timeout=30).json()
                if run["status"] in ("finished", "failed"):
                    runs.append(run)
                    break
                if time.time() - t0 > timeout:
                    raise TimeoutError(f"run {rid} not done after {timeout} s")
                time.sleep(0.2)
    after = {k: rss_mib(p) for k, p in pids.items()}
    return {"copies": copies, "wall_s": round(time.time() - t0, 2),
            "outcomes": [r["outcome"] for r in runs],
            "rss_before_mib": {k: round(v, 1) for k, v in before.items()},
            "peak_mib": {k: round(sampler.peak[k] - before[k], 1) for k in pids},
            "held_mib": {k: round(after[k] - before[k], 1) for k in pids}}


def run(extra: int = 4000, timeout: float = 600.0, progress=print) -> dict:
    plain, crowded = documents(extra)
    with tempfile.TemporaryDirectory() as tmp:
        from l2s.tools.bench_stack import _port

        stack = Stack(zenoh_port=_port(), http_port=_port(), db_path=f"{tmp}/bench.db",
                      log_dir=f"{tmp}/logs", world_model=False,
                      extra_env={"L2S_MAX_BODY_BYTES": str(64 * 1024 * 1024)})
        stack.start()
        try:
            stack.wait_ready(timeout=180)
            pids = {"gateway": stack.procs["gw0"].pid, "simulator": stack.procs["sim0"].pid,
                    "planner": stack.procs["plan0"].pid}
            cases = {}
            with httpx.Client() as http:
                progress("warm-up (imports, compiled kernels; not counted) ...")
                warm = _case(http, stack.url, pids, plain, 1, timeout)
                order = (("plain_x1", plain, 1), (f"static{extra}_x1", crowded, 1),
                         ("plain_x3", plain, 3), (f"static{extra}_x3", crowded, 3))
                for name, xml, copies in order:
                    progress(f"{name} ...")
                    cases[name] = _case(http, stack.url, pids, xml, copies, timeout)
                    progress(f"{name}: peak {cases[name]['peak_mib']} MiB, "
                             f"held {cases[name]['held_mib']} MiB")
        finally:
            stack.stop()
    over = {}
    for copies in (1, 3):
        a, b = cases[f"plain_x{copies}"], cases[f"static{extra}_x{copies}"]
        over[f"x{copies}"] = {k: round(b["peak_mib"][k] - a["peak_mib"][k], 1)
                              for k in a["peak_mib"]}
    return {"extra_static_obstacles": extra, "document_bytes": {"plain": len(plain.encode()),
                                                                 "crowded": len(crowded.encode())},
            "warm_up": warm, "cases": cases, "crowded_minus_plain_peak_mib": over,
            "note": "RSS sampled every 20 ms; the machine may be busy (other processes)"}


def main(json_path: str | None, extra: int = 4000) -> dict:
    res = run(extra)
    if json_path:
        write_json(json_path, res)
    print(res["crowded_minus_plain_peak_mib"])
    return res
