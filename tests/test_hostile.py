"""Integration: hostile and malformed bus traffic against real processes, and `l2s up`'s
own supervision and token handling (started the way a user starts it: `make up`)."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import msgpack
import pytest

from l2s.net import messages, wire
from l2s.net.bus import Bus, BusSettings, run_keys, sim_keys
from tests.test_services import free_port, running_stack, submit, until, wait_health, wait_run

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "proto" / "examples"
VALID = "0123456789abcdef" * 2
HOSTILE_IDS = ["", "a//b", "a#b", "a?b", "*", "**", "x/y", "x" * 10_000, "0123456789ABCDEF" * 2,
               7, None]
ALIVE = ("simulator", "planner", "world_model", "gateway")


def example(kind: str) -> dict:
    """A golden message of proto/examples as a plain body (arrays in wire form)."""
    raw = msgpack.unpackb((EXAMPLES / f"{kind}.msgpack").read_bytes(), raw=False)
    raw.pop("v"), raw.pop("type")
    return raw


def packed(kind: str, **changes) -> bytes:
    return msgpack.packb({"v": 1, "type": kind, **example(kind), **changes}, use_bin_type=True)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with running_stack(tmp_path_factory.mktemp("hostile")) as st:
        yield st


def _dropped(stack, replica: str) -> int:
    text = (Path(stack.log_dir) / f"{replica}.log").read_text(errors="replace")
    return sum('"dropped_' in ln or '"start_rejected"' in ln for ln in text.splitlines())


def test_hostile_run_ids_and_malformed_messages_on_every_topic_kill_nothing(stack):
    pids = {r: p.pid for r, p in stack.procs.items()}
    before = {r: _dropped(stack, r) for r in ("sim0", "plan0", "wm0", "gw0")}
    bus = Bus("tester", BusSettings(connect=[f"tcp/127.0.0.1:{stack.zenoh_port}"]), replica="t0")
    sim = sim_keys("sim0")
    topics = {"scene": "scene", "observation": "observation", "goal": "goal", "plan": "plan",
              "result": "result", "candidates": "candidates"}
    junk = [b"", b"\xc1\xc1", b"not msgpack at all", msgpack.packb([1, 2, 3]),
            wire.encode("ack", {"run_ids": []}), msgpack.packb({"v": 1, "type": "plan"})]
    served = {"n": 0}
    # under the senders the services accept (l2s/run/<id>/<topic>/<sender>), so the junk
    # reaches the content checks behind the sender check
    senders = {"scene": "sim0", "observation": "sim0", "result": "sim0", "plan": "plan0",
               "candidates": "plan0", "goal": "wm0"}

    def key(kind: str) -> str:
        return run_keys(VALID, senders[kind])[kind]

    def rogue_outbox(_key, _msg):      # the gateway polls l2s/sim/*/results: answer junk
        served["n"] += 1
        bodies = [packed("results", simulator="a/b"), packed("results", held=["**"]),
                  packed("results", results=[{**example("result"), "run_id": "x/y"}]),
                  b"\xc1", packed("results", results="nope")]
        return bodies[served["n"] % len(bodies)]

    try:
        bus.queryable(sim_keys("rogue")["results"], rogue_outbox)
        for bad in HOSTILE_IDS:
            # the start query that killed the simulator, and its other queryables
            replies = bus.query(sim["start"], packed("start", run_id=bad), timeout=3)
            assert replies == [], bad
            assert bus.query(sim["ack"], packed("ack", run_ids=[VALID, bad]), timeout=3) == []
            # every subscribed topic, with the bad id in the body (keys carry a valid one)
            for kind in topics:
                bus.session.put(key(kind), packed(kind, run_id=bad))
            for kind in ("observation", "goal", "plan"):
                bus.session.put(key(kind), packed(kind, planner=bad))
            bus.session.put(key("observation"), packed("observation", simulator=bad))
        for kind in topics:             # odd sender chunks (keys a service parses)
            for sender in ("**", "x/y", "plan0/extra"):
                bus.session.put(f"l2s/run/{VALID}/{kind}/{sender}", packed(kind))
        for wild in ("*", "**", "not-hex"):       # the scene queryable takes the id from the key
            assert bus.query(f"{sim['scene']}/{wild}", timeout=3) == []
        for kind in topics:
            for payload in junk:
                bus.session.put(key(kind), payload)
            bus.session.put(key(kind), packed(kind, cycle="x"))
        for payload in junk:
            assert bus.query(sim["start"], payload or None, timeout=3) == []
            replies = bus.query(sim["ack"], payload or None, timeout=3)
            assert replies == [] or [wire.decode(r)["acked"] for r in replies] == [0]
        # every service has logged drops, and the gateway has polled the rogue outbox
        until(lambda: all(_dropped(stack, r) > before[r] + 5 for r in before) and served["n"] > 5,
              timeout=60, what="every service logging dropped messages")
    finally:
        bus.close()
    wait_health(stack.url, lambda h: h["status"] == "ok" and all(h["services"][s] for s in ALIVE))
    assert {r: p.pid for r, p in stack.procs.items()} == pids
    assert all(p.poll() is None for p in stack.procs.values())
    assert wait_run(stack.url, submit(stack.url, "B125", 5))["outcome"] == "success"
    assert wait_run(stack.url, submit(stack.url, "RL2", 4))["status"] == "finished"
    logs = "".join(p.read_text(errors="replace") for p in Path(stack.log_dir).glob("*.log"))
    assert "Traceback" not in logs and "Invalid Key Expr" not in logs
    assert "must be a run id (32 lowercase hex digits)" in logs


def test_run_ids_are_checked_before_any_key_is_built():
    for bad in ("", "a//b", "a#b", "a?b", "**", "x/y", "x" * 10_000):
        with pytest.raises(wire.WireError, match="run id"):
            run_keys(bad)
        with pytest.raises(wire.WireError, match="start.run_id must be a run id"):
            messages.read_start({"type": "start", "run_id": bad, "setting": "B1",
                                 "scenario": {}})
    with pytest.raises(wire.WireError, match="simulator must be a replica id"):
        sim_keys("a/b")
    assert run_keys(messages.new_run_id())["plan"].startswith("l2s/run/")


# ------------------------------------------------------------------- `make up` / `l2s up`
def _children(pid: int) -> dict[int, str]:
    """Child pid -> command line of a process (from /proc)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            try:
                out[int(child)] = Path(f"/proc/{child}/cmdline").read_bytes().replace(
                    b"\0", b" ").decode()
            except OSError:
                pass
    return out


def _descendants(pid: int) -> dict[int, str]:
    out, todo = {}, [pid]
    while todo:
        for child, cmd in _children(todo.pop()).items():
            out[child] = cmd
            todo.append(child)
    return out


def _service_pid(up_pid: int, service: str) -> int | None:
    found = [p for p, cmd in _children(up_pid).items() if f"services.{service}" in cmd]
    return found[0] if found else None


def test_make_up_hands_the_token_to_the_gateway_and_restarts_a_killed_child(tmp_path):
    """`make up` (the Makefile's own recipe, its venv pointed at this one) with
    L2S_API_TOKEN set: writes need the token; a simulator killed with SIGKILL comes back
    and the next run succeeds."""
    port, zport = free_port(), free_port()
    stamp = tmp_path / "installed"
    stamp.touch()                      # the venv is installed: the recipe's install is a no-op
    venv = Path(sys.executable).parent.parent
    env = {**os.environ, "L2S_API_TOKEN": "t0ken", "PYTHONPATH": str(REPO)}
    args = (f"--port {port} --zenoh-port {zport} --db {tmp_path / 'up.db'} "
            f"--logs {tmp_path / 'logs'} --checkpoint {REPO / 'checkpoints' / 'default'}")
    out = open(tmp_path / "make.out", "wb")
    make = subprocess.Popen(["make", "-s", "-C", str(REPO), "up", f"VENV={venv}",
                             f"STAMP={stamp}", f"UP_ARGS={args}"], env=env, stdout=out,
                            stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_health(url, lambda h: h["status"] == "ok", timeout=180)
        until(lambda: "pids: " in (tmp_path / "make.out").read_text(), timeout=30,
              what="l2s up saying it is up")
        up_pid = next(p for p, cmd in _descendants(make.pid).items()
                      if "bin/l2s up " in cmd)
        body = {"setting": "B125", "scenario": {"suite": "test", "seed": 0, "index": 1}}
        auth = {"Authorization": "Bearer t0ken"}
        assert httpx.post(f"{url}/scenarios", json=body, timeout=30).status_code == 401
        assert httpx.post(f"{url}/scenarios", json=body, timeout=30,
                          headers={"Authorization": "Bearer wrong"}).status_code == 401
        ok = httpx.post(f"{url}/scenarios", json=body, headers=auth, timeout=30)
        assert ok.status_code == 202, ok.text
        assert wait_run(url, ok.json()["run_id"])["outcome"] == "success"

        victim = _service_pid(up_pid, "simulator")
        assert victim is not None, _children(up_pid)
        os.kill(victim, signal.SIGKILL)
        wait_health(url, lambda h: not h["services"]["simulator"], timeout=30)
        until(lambda: _service_pid(up_pid, "simulator") not in (None, victim), timeout=60,
              what="a new simulator process")
        wait_health(url, lambda h: h["status"] == "ok" and h["services"]["simulator"] == ["sim0"],
                    timeout=120)
        again = httpx.post(f"{url}/scenarios", json={**body, "scenario": {
            "suite": "test", "seed": 0, "index": 2}}, headers=auth, timeout=30)
        assert wait_run(url, again.json()["run_id"], timeout=120)["outcome"] == "success"
        text = (tmp_path / "make.out").read_text()
        assert "supervisor: sim0 exited with -9" in text and "supervisor: sim0 restarted" in text
        assert "supervisor" in (tmp_path / "logs" / "sim0.log").read_text()
    finally:
        if make.poll() is None:
            os.killpg(make.pid, signal.SIGINT)      # Ctrl-C, as a user stops it
            try:
                make.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(make.pid, signal.SIGKILL)
                make.wait()
        out.close()
    assert "stopped" in (tmp_path / "make.out").read_text()
