"""`l2s bench stack`: the closed loop through the services versus in-process.

1. Latency: `latency_runs` scenarios one at a time through a fresh local stack; per cycle the
   simulator measures observation built and published -> plan applied (`loop_ms`); the
   median of each of its segments is reported too (`latency_ms`: to_world_model,
   world_model (of it inference), goal_to_planner, planning, planner_out, apply;
   to_planner runs beside the world model).
2. Throughput: an n-scenario suite through the same stack (the simulator runs up to 8 runs
   concurrently), wall time from POST /suites to done, and its per-cycle loop times.
3. The same n scenarios in-process (`l2s eval`), wall time.

`url` (`l2s bench stack --url http://HOST:PORT`): steps 1 and 2 run against a stack that is
already up there (e.g. the compose deployment's gateway) instead of a fresh local one.

`busy` > 0 (`l2s bench stack --busy N`): each latency scenario is driven twice, idle and then
with N other processes spinning (l2s.tools.busy; paused between), and the busy loop times
are reported beside the idle ones (`latency_busy_ms`, `busy_over_idle`), with the load
average before and after.

`l2s bench stack --secure`: the closed-loop latency through the authenticated,
access-controlled bus (Stack(secure=True): user/password, router ACL, clients through the
router) beside today's open peer-mode stack, both stacks up at once and the latency runs
alternated between them (so a load that drifts on a shared machine falls on both alike);
`latency_runs` each, no suite.
"""
from __future__ import annotations

import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from l2s.core.setting import needs_goal
from l2s.net.stack import Stack
from l2s.core.results import write_json
from l2s.tools.busy import Busy, load_average, ratio
from l2s.world_model.checkpoints import checkpoint_for


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stats(v) -> dict:
    v = np.asarray(v, float)
    return {"median": round(float(np.median(v)), 3), "p95": round(float(np.percentile(v, 95)), 3),
            "p99": round(float(np.percentile(v, 99)), 3), "mean": round(float(v.mean()), 3),
            "cycles": int(v.size)}


def _cycles(http: httpx.Client, url: str, run_ids: list[str]) -> list[dict]:
    out = []
    for rid in run_ids:
        out += [c for c in http.get(f"{url}/runs/{rid}/cycles").json() if "loop_ms" in c]
    return out


def _breakdown(cycles: list[dict]) -> dict:
    """Median ms of each segment the simulator records per cycle (`latency_ms`)."""
    keys = sorted({k for c in cycles for k in (c.get("latency_ms") or {})})
    out = {}
    for k in keys:
        v = [c["latency_ms"][k] for c in cycles if c["latency_ms"].get(k) is not None]
        if v:
            out[k] = round(float(np.median(v)), 3)
    return out


def _wait(http: httpx.Client, url: str, suite_id: str, progress) -> dict:
    while True:
        st = http.get(f"{url}/suites/{suite_id}").json()
        if st["done"]:
            return st
        progress(f"  {st['progress']}")
        time.sleep(2.0)


def _drive_one(http: httpx.Client, url: str, setting: str, seed: int, index: int) -> str:
    r = http.post(f"{url}/scenarios", json={"setting": setting, "scenario": {
        "suite": "test", "seed": seed + 1000, "index": index}}).json()
    while http.get(f"{url}/runs/{r['run_id']}").json()["status"] in ("queued", "running"):
        time.sleep(0.05)
    return r["run_id"]


def _latency(http: httpx.Client, url: str, ids: list[str]) -> dict:
    cycles = _cycles(http, url, ids)
    if not cycles:
        runs = [http.get(f"{url}/runs/{i}").json() for i in ids]
        raise RuntimeError("bench stack: no cycle was driven; runs ended as "
                           f"{[(r['outcome'], r['reason']) for r in runs]}")
    out = _stats([c["loop_ms"] for c in cycles])
    out["breakdown_median_ms"] = _breakdown(cycles)
    return out


def run(setting: str = "RL2", n: int = 300, seed: int = 0, latency_runs: int = 20,
        checkpoint: str | None = None, progress=print, busy: int = 0,
        url: str | None = None) -> dict:
    checkpoint = checkpoint_for("synthetic", checkpoint)
    stack = None
    if url is None:
        tmp = Path(tempfile.mkdtemp(prefix="l2s-bench-"))
        stack = Stack(zenoh_port=_port(), http_port=_port(), db_path=str(tmp / "bench.db"),
                      log_dir=str(tmp / "logs"), checkpoint=checkpoint,
                      world_model=needs_goal(setting)).start()
    # one client for the whole benchmark: a new httpx client per request builds an SSL context
    # (~10 ms of CPU), which at 20 polls/s would load the cores the services are measured on
    http = httpx.Client(timeout=60.0)
    busy_out = None
    try:
        if stack is not None:
            stack.wait_ready(timeout=180)
            url = stack.url
        else:
            url = url.rstrip("/")
            try:
                health = http.get(f"{url}/healthz", timeout=10.0)
            except httpx.HTTPError as exc:
                raise RuntimeError(f"--url {url}: no gateway answers ({exc})") from None
            if health.status_code != 200:
                raise RuntimeError(f"--url {url}: /healthz answered {health.status_code}: "
                                   f"{health.text[:200]}")
        progress(f"stack up at {url}; latency: {latency_runs} runs one at a time"
                 + (f", each idle and with {busy} busy processes" if busy else ""))
        ids, busy_ids, load_before = [], [], load_average()
        with Busy(busy) as spinners:
            for i in range(latency_runs):
                ids.append(_drive_one(http, url, setting, seed, i))
                if busy:
                    spinners.resume()
                    busy_ids.append(_drive_one(http, url, setting, seed, i))
                    spinners.pause()
        latency = _latency(http, url, ids)
        if busy:
            loaded = _latency(http, url, busy_ids)
            busy_out = {"processes": busy, "latency_busy_ms": loaded,
                        "busy_over_idle": {k: ratio(loaded[k], latency[k])
                                           for k in ("median", "p95", "p99")},
                        "load_average": [load_before, load_average()]}
            progress(f"busy latency {loaded}")
        progress(f"latency {latency}; suite of {n}")
        t0 = time.time()
        r = http.post(f"{url}/suites", json={"settings": [setting], "suite": "test", "n": n,
                                              "seed": seed}).json()
        st = _wait(http, url, r["suite_id"], progress)
        wall = time.time() - t0
        runs = http.get(f"{url}/runs", params={"suite_id": r["suite_id"], "limit": 1000}).json()
        suite_loop = _stats([c["loop_ms"] for c in _cycles(http, url, [x["id"] for x in runs])])
        row = st["table"][0] if st["table"] else {}
    finally:
        http.close()
        if stack is not None:
            stack.stop()
    progress(f"suite done in {wall:.1f} s; in-process eval of the same {n}")
    from l2s.planner.buffers import set_planner_threads
    from l2s.sim.episode import EpisodeConfig
    from l2s.sim.evaluate import evaluate
    from l2s.sim.generator import generate_scenario

    set_planner_threads(1)
    proposer, pid = None, ""
    if needs_goal(setting):
        from l2s.world_model.inference import load_proposer

        proposer = load_proposer(checkpoint, "cpu")
        pid = proposer.checkpoint_id
    t1 = time.time()
    facs = [(lambda i=i: generate_scenario("test", seed, i)) for i in range(n)]
    res = evaluate(facs, EpisodeConfig(setting), f"suite:test:{n}:{seed}", None, proposer, pid,
                   progress=False)
    wall_in = time.time() - t1
    return {
        "setting": setting, "n": n, "seed": seed, "cpus": os.cpu_count(),
        "stack_at": url if stack is None else "local processes (l2s.net.stack)",
        "latency_one_run_at_a_time_ms": latency,
        **({"busy": busy_out} if busy_out else {}),
        "stack": {"wall_s": round(wall, 2), "loop_ms": suite_loop,
                  "success_rate": row.get("success_rate"), "progress": st["progress"]},
        "in_process": {"wall_s": round(wall_in, 2), "success_rate": res["success_rate"]},
        "stack_over_in_process_wall": round(wall / wall_in, 2),
        "targets": {"latency_median_ms": 5.0, "latency_p99_ms": 15.0,
                    "busy_median_over_idle_max": 3.0, "busy_p99_ms": 25.0},
    }


def secure_vs_open(setting: str = "RL2", seed: int = 0, latency_runs: int = 20,
                   checkpoint: str | None = None, progress=print) -> dict:
    """Median / p95 / p99 loop_ms of the open (peer) and the secure (client, ACL) stack."""
    checkpoint = checkpoint_for("synthetic", checkpoint)
    tmp = Path(tempfile.mkdtemp(prefix="l2s-bench-secure-"))
    stacks = {name: Stack(zenoh_port=_port(), http_port=_port(), db_path=str(tmp / f"{name}.db"),
                          log_dir=str(tmp / f"logs-{name}"), checkpoint=checkpoint,
                          world_model=needs_goal(setting), secure=name == "secure")
              for name in ("open", "secure")}
    http = httpx.Client(timeout=60.0)
    ids: dict[str, list[str]] = {name: [] for name in stacks}
    try:
        for st in stacks.values():
            st.start()
        for st in stacks.values():
            st.wait_ready(timeout=180)
        progress(f"both stacks up; {latency_runs} {setting} runs each, alternated")
        load_before = load_average()
        for i in range(latency_runs):
            for name, st in stacks.items():
                ids[name].append(_drive_one(http, st.url, setting, seed, i))
        out = {name: _latency(http, st.url, ids[name]) for name, st in stacks.items()}
    finally:
        http.close()
        for st in stacks.values():
            st.stop()
    return {"setting": setting, "latency_runs": latency_runs, "cpus": os.cpu_count(),
            "load_average": [load_before, load_average()],
            "open_peer_ms": out["open"], "secure_client_ms": out["secure"],
            "secure_over_open": {k: ratio(out["secure"][k], out["open"][k])
                                 for k in ("median", "p95", "p99")}}


def main(json_path: str | None, setting: str, n: int, checkpoint: str, busy: int = 0,
         secure: bool = False, url: str | None = None) -> dict:
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if secure:
        res = secure_vs_open(setting, checkpoint=checkpoint, progress=say)
    else:
        res = run(setting, n, checkpoint=checkpoint, busy=busy, url=url, progress=say)
    if json_path:
        write_json(json_path, res)
    print(json.dumps(res, indent=1))
    return res
