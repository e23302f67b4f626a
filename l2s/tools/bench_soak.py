"""`l2s bench soak`: many runs through a fresh local stack, counted run by run.

Half of the runs come as suites (B125 and RL2 alternating), the other half as single
scenarios submitted by `concurrency` clients, each submitting one run and waiting for it
before the next. At the end every accepted run id is looked up: `lost` (accepted, unknown
to the gateway), `stuck` (not finished or failed when the soak's deadline passed),
`duplicated` (delivered more than once, or one id twice), `failed` with its reasons. The
resident memory of each service process is read from /proc at the start (after a warm-up
run) and at the end, so growth per service is reported beside the counts.
"""
from __future__ import annotations

import collections
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from l2s.core.results import write_json
from l2s.net.stack import Stack
from l2s.tools.bench_stack import _port
from l2s.tools.busy import load_average
from l2s.world_model.checkpoints import checkpoint_for

SETTINGS = ("B125", "RL2")


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        return None
    return None


def _memory(stack: Stack) -> dict:
    return {replica: rss_mib(proc.pid) for replica, proc in stack.procs.items()}


def run(n: int = 1000, concurrency: int = 8, seed: int = 0, checkpoint: str | None = None,
        timeout_s: float = 3600.0, progress=print) -> dict:
    checkpoint = checkpoint_for("synthetic", checkpoint)
    tmp = Path(tempfile.mkdtemp(prefix="l2s-soak-"))
    stack = Stack(zenoh_port=_port(), http_port=_port(), db_path=str(tmp / "soak.db"),
                  log_dir=str(tmp / "logs"), checkpoint=checkpoint).start()
    accepted: list[str] = []
    lock = threading.Lock()
    errors: list[str] = []
    try:
        stack.wait_ready(timeout=180)
        url = stack.url
        with httpx.Client(timeout=60.0) as http:       # warm-up: every code path compiled
            for s in SETTINGS:
                r = http.post(f"{url}/scenarios", json={"setting": s, "scenario": {
                    "suite": "val", "seed": seed, "index": 0}}).json()
                while http.get(f"{url}/runs/{r['run_id']}").json()["status"] in ("queued",
                                                                                 "running"):
                    time.sleep(0.1)
        mem_start, t0 = _memory(stack), time.time()
        deadline = t0 + timeout_s
        n_suite = n // 2
        suites = []
        with httpx.Client(timeout=60.0) as http:
            per = max(1, n_suite // 10)                  # ten suites, settings alternating
            left, k = n_suite, 0
            while left > 0:
                size = min(per, left)
                r = http.post(f"{url}/suites", json={"settings": [SETTINGS[k % 2]],
                                                     "suite": "test", "n": size,
                                                     "seed": seed + k}).json()
                suites.append(r["suite_id"])
                left, k = left - size, k + 1
            for sid in suites:
                accepted += [x["id"] for x in http.get(f"{url}/runs", params={
                    "suite_id": sid, "limit": 1000}).json()]
        singles = iter(range(n - n_suite))

        def client(worker: int) -> None:
            with httpx.Client(timeout=60.0) as http:
                while time.time() < deadline:
                    with lock:
                        i = next(singles, None)
                    if i is None:
                        return
                    try:
                        r = http.post(f"{url}/scenarios", json={
                            "setting": SETTINGS[i % 2], "scenario": {
                                "suite": "test", "seed": seed + 100, "index": i}})
                        if r.status_code != 202:
                            with lock:
                                errors.append(f"POST /scenarios {r.status_code}: {r.text[:200]}")
                            continue
                        rid = r.json()["run_id"]
                        with lock:
                            accepted.append(rid)
                        while time.time() < deadline and http.get(
                                f"{url}/runs/{rid}").json()["status"] in ("queued", "running"):
                            time.sleep(0.1)
                    except httpx.HTTPError as exc:
                        with lock:
                            errors.append(f"worker {worker}: {type(exc).__name__}: {exc}")

        workers = [threading.Thread(target=client, args=(w,)) for w in range(concurrency)]
        for w in workers:
            w.start()
        with httpx.Client(timeout=60.0) as http:
            while time.time() < deadline:
                states = collections.Counter(
                    http.get(f"{url}/runs/{rid}").json()["status"] for rid in list(accepted)[-50:])
                done = all(not w.is_alive() for w in workers) and all(
                    http.get(f"{url}/suites/{sid}").json()["done"] for sid in suites)
                progress(f"  {len(accepted)} accepted; last 50: {dict(states)}")
                if done:
                    break
                time.sleep(5.0)
            for w in workers:
                w.join(timeout=max(0.0, deadline - time.time()) + 1.0)
            wall = time.time() - t0
            mem_end = _memory(stack)
            rows = {}
            for rid in accepted:
                r = http.get(f"{url}/runs/{rid}")
                rows[rid] = r.json() if r.status_code == 200 else None
    finally:
        stack.stop()
    lost = [rid for rid, row in rows.items() if row is None]
    stuck = [rid for rid, row in rows.items() if row and row["status"] in ("queued", "running")]
    dup = [rid for rid, row in rows.items() if row and (row.get("deliveries") or 0) > 1]
    dup += [rid for rid, c in collections.Counter(accepted).items() if c > 1]
    failed = [row for row in rows.values() if row and row["status"] == "failed"]
    reasons = collections.Counter(str(r.get("reason"))[:120] for r in failed)
    return {
        "runs": n, "accepted": len(accepted), "concurrency": concurrency, "wall_s": round(wall, 1),
        "lost": len(lost), "stuck": len(stuck), "duplicated": len(dup),
        "finished": sum(1 for r in rows.values() if r and r["status"] == "finished"),
        "failed": len(failed), "failure_reasons": dict(reasons.most_common(10)),
        "client_errors": errors[:20],
        "memory_mib": {replica: {"start": mem_start.get(replica), "end": mem_end.get(replica),
                                 "growth": (None if mem_start.get(replica) is None
                                            or mem_end.get(replica) is None else
                                            round(mem_end[replica] - mem_start[replica], 1))}
                       for replica in mem_start},
        "load_average_end": load_average(), "logs": str(tmp / "logs"),
        "ok": not lost and not stuck and not dup,
    }


def main(json_path: str | None, n: int, concurrency: int, checkpoint: str) -> dict:
    res = run(n, concurrency, checkpoint=checkpoint,
              progress=lambda m: print(m, file=sys.stderr, flush=True))
    if json_path:
        write_json(json_path, res)
    print(json.dumps(res, indent=1))
    return res
