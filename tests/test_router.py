"""l2s's own Zenoh router (`python -m l2s.net.router`, the compose/k8s router image)."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

REPO = Path(__file__).resolve().parents[1]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _router(env: dict) -> subprocess.Popen:
    full = {**os.environ, "PYTHONPATH": str(REPO), **env}
    if "L2S_ZENOH_CONFIG" not in env:
        full.pop("L2S_ZENOH_CONFIG", None)
    return subprocess.Popen([sys.executable, "-m", "l2s.net.router"], env=full, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _probe(env: dict) -> int:
    return subprocess.run([sys.executable, "-m", "l2s.net.router", "--probe"], cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO), **env}).returncode


def _wait_probe(env: dict, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read()
        if _probe(env) == 0:
            return
        time.sleep(0.2)
    raise AssertionError("router never accepted connections")


def _stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    return out


def _roundtrip(port: int) -> None:
    """Two client sessions exchange a sample through the router (clients never meet directly)."""
    def client():
        c = zenoh.Config()
        c.insert_json5("mode", '"client"')
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        return zenoh.open(c)

    a, b = client(), client()
    try:
        got = []
        sub = b.declare_subscriber("l2s/test/router", lambda s: got.append(s.payload.to_bytes()))
        deadline = time.monotonic() + 15
        while not got and time.monotonic() < deadline:
            a.put("l2s/test/router", b"hello")
            time.sleep(0.1)
        sub.undeclare()
        assert got and got[0] == b"hello"
    finally:
        a.close()
        b.close()


def test_router_routes_between_clients_and_stops_on_sigterm():
    port = _port()
    env = {"L2S_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}"}
    assert _probe(env) == 1                       # nothing listens yet: the probe says so
    proc = _router(env)
    try:
        _wait_probe(env, proc)
        _roundtrip(port)
    finally:
        out = _stop(proc)
    events = [json.loads(line)["event"] for line in out.splitlines() if line.startswith("{")]
    assert events == ["router_started", "router_stopped"]


def test_router_takes_listen_endpoints_from_its_config_file(tmp_path):
    port = _port()
    cfg = tmp_path / "router.json5"
    cfg.write_text('{ // a Zenoh JSON5 config, as for authentication/ACL\n'
                   f'  listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},\n'
                   '  scouting: { multicast: { enabled: false } } }\n')
    proc = _router({"L2S_ZENOH_CONFIG": str(cfg), "L2S_ZENOH_LISTEN": ""})
    try:
        _wait_probe({"L2S_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}"}, proc)
        _roundtrip(port)
    finally:
        out = _stop(proc)
    assert json.loads(out.splitlines()[0])["config"] == str(cfg)


@pytest.mark.parametrize("content,needle", [(None, "no such file"),
                                            ("{ mode: ", "not a valid Zenoh JSON5 config")])
def test_bad_config_file_is_named_with_the_reason(tmp_path, content, needle):
    cfg = tmp_path / "router.json5"
    if content is not None:
        cfg.write_text(content)
    proc = _router({"L2S_ZENOH_CONFIG": str(cfg), "L2S_ZENOH_LISTEN": f"tcp/127.0.0.1:{_port()}"})
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    line = json.loads(out.strip().splitlines()[-1])
    assert line["event"] == "startup_failed"
    assert "L2S_ZENOH_CONFIG=" in line["error"] and needle in line["error"]
