"""The real deployment: compose.yaml on a container engine (`make compose-test`, from .ci/run).

Not part of `make test` (tests/ is its testpaths; this folder is not): it needs an engine
(DOCKER_HOST: docker/engine.sh sets podman's Docker API up) and the images of `make images`.
Without them every test here fails with the reason; none is skipped. One module-scoped stack
(project `l2s-citest`, its own port and volume), the tests in file order:
up healthy with 2 simulators and 2 planners -> the bus refuses a bare session -> demo -> a 40-run suite exactly once on both
replicas -> down/up keeps the database -> down leaves nothing running.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
PROJECT = os.environ.get("L2S_CITEST_PROJECT", "l2s-citest")
SCALE = ["--scale", "simulator=2", "--scale", "planner=2"]
TIMINGS: dict[str, float] = {}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


PORT = int(os.environ.get("L2S_CITEST_PORT") or _free_port())
URL = f"http://127.0.0.1:{PORT}"


def compose(*args, check=True, timeout=600) -> subprocess.CompletedProcess:
    exe = shutil.which("docker-compose", path=str(BIN)) or shutil.which("docker-compose")
    assert exe, "docker-compose (PyPI compose-go, the dev extra) is not installed"
    assert os.environ.get("DOCKER_HOST"), \
        "DOCKER_HOST is not set: run `make compose-test` (docker/engine.sh starts the engine)"
    env = {**os.environ, "L2S_GATEWAY_PORT": str(PORT)}
    proc = subprocess.run([exe, "-p", PROJECT, "-f", str(REPO / "compose.yaml"), *args],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    if check:
        assert proc.returncode == 0, (f"docker-compose {' '.join(args)} exited "
                                      f"{proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def containers(all_=False) -> list[dict]:
    out = compose("ps", "--format", "json", *(["-a"] if all_ else [])).stdout.strip()
    if not out:
        return []
    if out.startswith("["):
        return json.loads(out)
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def logs() -> str:
    return compose("logs", "--no-color", "--tail", "30", check=False).stdout[-6000:]


def up() -> float:
    t0 = time.monotonic()
    proc = compose("up", "-d", "--wait", "--wait-timeout", "300", *SCALE, check=False)
    assert proc.returncode == 0, f"compose up failed:\n{proc.stderr[-3000:]}\n{logs()}"
    return time.monotonic() - t0


def wait_suite(http: httpx.Client, suite_id: str, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = http.get(f"{URL}/suites/{suite_id}").json()
        if st["done"]:
            return st
        time.sleep(1.0)
    raise AssertionError(f"suite {suite_id} not done in {timeout} s: {st['progress']}\n{logs()}")


@pytest.fixture(scope="module")
def stack():
    compose("down", "-v", "--remove-orphans", check=False)     # a previous run's leftovers
    TIMINGS["up_s"] = up()
    http = httpx.Client(timeout=30.0)
    try:
        yield http
    finally:
        http.close()
        t0 = time.monotonic()
        compose("down", "-v", "--remove-orphans", "--timeout", "30", check=False)
        TIMINGS["final_down_s"] = time.monotonic() - t0
        print(f"\ncompose-test timings (s): {json.dumps({k: round(v, 1) for k, v in TIMINGS.items()})}")


def test_every_container_healthy_and_gateway_answers(stack):
    cs = containers()
    by_service: dict[str, list[dict]] = {}
    for c in cs:
        by_service.setdefault(c["Service"], []).append(c)
    assert {s: len(v) for s, v in by_service.items()} == {
        "router": 1, "simulator": 2, "planner": 2, "world_model": 1, "gateway": 1}, cs
    for c in cs:
        assert c["State"] == "running" and "healthy" in c.get("Health", c.get("Status", "")), c
    health = stack.get(f"{URL}/healthz")
    assert health.status_code == 200, health.text


def test_the_bus_is_authenticated_and_a_bare_session_refused(stack):
    """compose's default bus (make bus-secrets): the router runs the generated config, each
    service logged in as its role, and a session without credentials cannot open."""
    assert '"config": "/etc/l2s/zenoh/router.json5"' in compose("logs", "--no-color",
                                                                "router").stdout
    probe = ("import zenoh\nfrom l2s.net.bus import BusSettings\n"
             "try:\n    zenoh.open(BusSettings(connect=['tcp/router:7447']).config()).close()\n"
             "    print('OPENED')\nexcept zenoh.ZError as exc:\n    print('REFUSED', exc)\n")
    out = compose("exec", "-T", "gateway", "python", "-c", probe, check=False, timeout=120)
    assert "REFUSED" in out.stdout, out.stdout + out.stderr
    assert "OPENED" not in out.stdout


def test_demo_passes_through_the_gateway(stack):
    t0 = time.monotonic()
    proc = subprocess.run([str(BIN / "l2s"), "demo", "--url", URL], capture_output=True,
                          text=True, timeout=600)
    TIMINGS["demo_s"] = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "starting one" not in proc.stderr      # it used the compose stack, not its own
    assert "success_rate" in proc.stdout and len(proc.stdout.strip().splitlines()) >= 2


def test_forty_runs_served_exactly_once_by_both_replicas(stack):
    t0 = time.monotonic()
    r = stack.post(f"{URL}/suites", json={"settings": ["B125"], "suite": "test", "n": 40,
                                          "seed": 15})
    assert r.status_code == 202, r.text
    suite_id = r.json()["suite_id"]
    st = wait_suite(stack, suite_id, timeout=480)
    TIMINGS["suite40_s"] = time.monotonic() - t0
    assert st["progress"] == {"finished": 40}, st["progress"]
    ids = [x["id"] for x in stack.get(f"{URL}/runs", params={"suite_id": suite_id,
                                                                "limit": 1000}).json()]
    runs = [stack.get(f"{URL}/runs/{i}").json() for i in ids]
    assert len(runs) == 40 and len(set(ids)) == 40
    assert [x["id"] for x in runs if x["deliveries"] != 1] == []
    sims = {x["simulator"] for x in runs}
    planners = {x["planner"] for x in runs}
    assert len(sims) == 2, f"runs served by simulators {sims}, expected both replicas"
    assert len(planners) == 2, f"runs planned by {planners}, expected both replicas"
    (REPO / "artifacts").mkdir(exist_ok=True)
    (REPO / "artifacts" / "compose_suite40.json").write_text(json.dumps(
        {"suite_id": suite_id, "simulators": sorted(sims), "planners": sorted(planners),
         "deliveries": sorted({x["deliveries"] for x in runs}),
         "wall_s": round(TIMINGS["suite40_s"], 1)}, indent=1))


def test_database_survives_down_and_up(stack):
    runs = stack.get(f"{URL}/runs", params={"limit": 1000}).json()
    assert runs, "no run in the database before down"
    before = {x["id"]: x["status"] for x in runs}
    t0 = time.monotonic()
    compose("down", "--timeout", "30")                 # no -v: the volume stays
    TIMINGS["down_s"] = time.monotonic() - t0
    assert containers(all_=True) == [], "containers left after compose down"
    with pytest.raises(httpx.HTTPError):
        stack.get(f"{URL}/healthz", timeout=3.0)
    TIMINGS["up_again_s"] = up()
    after = {x["id"]: x["status"] for x in stack.get(f"{URL}/runs", params={"limit": 1000}).json()}
    assert after == before
