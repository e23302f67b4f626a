"""Several hosts: three network namespaces joined by veth links, the authenticated bus across
them (router config from `l2s bus-config`, every service a client with its role's user).

  root (this test) --veth-- A: router, gateway --veth-- B: simulator, planner
                            A --veth-- C: world model

A suite runs; mid-suite the A-B link goes down for 10 s and comes back: no accepted run is
lost (every run ends, exactly one result each) and the runs after the cut finish. A session
from host B without credentials is refused, one with a tool user's is let in.
Needs root (ip netns); fails, never skips, with the reason when namespaces cannot be made.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.test_services import until

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO / "checkpoints" / "default"
TAG = f"l2s{os.getpid() % 100000}"
NET = 10 + os.getpid() % 200          # 10.213.NET.x: one test run's addresses
ZPORT, HTTP = 7447, 8080


def sh(*cmd: str, check=True) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=check, timeout=30)


class Hosts:
    """Namespaces A, B, C; A holds the router and the gateway (reachable from here)."""

    def __init__(self):
        self.names = {h: f"{TAG}{h}" for h in "abc"}
        self.addr = {"root": f"10.213.{NET}.1", "a": f"10.213.{NET}.2",
                     "a-b": f"10.214.{NET}.1", "b": f"10.214.{NET}.2",
                     "a-c": f"10.215.{NET}.1", "c": f"10.215.{NET}.2"}
        self.made: list[str] = []
        self.link_ab = f"{TAG}ab"          # A's end of the A-B link

    def build(self) -> None:
        try:
            for ns in self.names.values():
                sh("ip", "netns", "add", ns)
                self.made.append(ns)
                sh("ip", "-n", ns, "link", "set", "lo", "up")
            a, b, c = (self.names[h] for h in "abc")
            self._veth(f"{TAG}r", None, self.addr["root"], f"{TAG}ra", a, self.addr["a"], 30)
            self._veth(self.link_ab, a, self.addr["a-b"], f"{TAG}ba", b, self.addr["b"], 24)
            self._veth(f"{TAG}ac", a, self.addr["a-c"], f"{TAG}ca", c, self.addr["c"], 24)
        except (subprocess.CalledProcessError, FileNotFoundError, PermissionError) as exc:
            self.destroy()
            detail = getattr(exc, "stderr", "") or str(exc)
            pytest.fail(f"cannot build network namespaces (needs root and iproute2): "
                        f"{' '.join(getattr(exc, 'cmd', []) or [])}: {detail.strip()}")

    def _veth(self, left, left_ns, left_ip, right, right_ns, right_ip, bits) -> None:
        sh("ip", "link", "add", left, "type", "veth", "peer", "name", right)
        for dev, ns, ip in ((left, left_ns, left_ip), (right, right_ns, right_ip)):
            if ns:
                sh("ip", "link", "set", dev, "netns", ns)
            pre = ("ip", "-n", ns) if ns else ("ip",)
            sh(*pre, "addr", "add", f"{ip}/{bits}", "dev", dev)
            sh(*pre, "link", "set", dev, "up")

    def exec(self, host: str, argv: list[str], env: dict, log: Path) -> subprocess.Popen:
        out = open(log, "ab")
        return subprocess.Popen(["ip", "netns", "exec", self.names[host], *argv], env=env,
                                stdout=out, stderr=subprocess.STDOUT, cwd=str(REPO))

    def link(self, up: bool) -> None:
        sh("ip", "-n", self.names["a"], "link", "set", self.link_ab, "up" if up else "down")

    def destroy(self) -> None:
        for ns in self.made:
            sh("ip", "netns", "del", ns, check=False)     # takes its veth ends with it
        sh("ip", "link", "del", f"{TAG}r", check=False)
        self.made = []


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("multihost")
    h = Hosts()
    h.build()
    procs: dict[str, subprocess.Popen] = {}
    try:
        bus = tmp / "bus"
        py = sys.executable
        done = subprocess.run([py, "-m", "l2s.cli", "bus-config", "--out", str(bus),
                               "--listen", f"tcp/0.0.0.0:{ZPORT}"], cwd=str(REPO),
                              capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
        assert done.returncode == 0, done.stderr
        base = {k: v for k, v in os.environ.items() if not k.startswith("L2S_")}
        base.update({"PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1", "L2S_PLANNER_THREADS": "1",
                     "L2S_TORCH_THREADS": "1", "OMP_NUM_THREADS": "1",
                     "L2S_ZENOH_MODE": "client", "L2S_DEVICE": "cpu",
                     "L2S_CHECKPOINT": str(CHECKPOINT)})

        def env(role: str, replica: str, router: str) -> dict:
            return {**base, "L2S_ZENOH_CONNECT": f"tcp/{router}:{ZPORT}", "L2S_REPLICA": replica,
                    "L2S_ZENOH_USER": role, "L2S_ZENOH_PASSWORD_FILE": str(bus / f"{role}.password")}

        procs["router"] = h.exec("a", [py, "-m", "l2s.net.router", str(bus / "router.json5")],
                                 base, tmp / "router.log")
        procs["gw0"] = h.exec("a", [py, "-m", "services.gateway"], {
            **env("gateway", "gw0", "127.0.0.1"), "L2S_HOST": h.addr["a"],
            "L2S_PORT": str(HTTP), "L2S_DB": str(tmp / "l2s.db")}, tmp / "gw0.log")
        procs["sim0"] = h.exec("b", [py, "-m", "services.simulator"],
                               env("simulator", "sim0", h.addr["a-b"]), tmp / "sim0.log")
        procs["plan0"] = h.exec("b", [py, "-m", "services.planner"],
                                env("planner", "plan0", h.addr["a-b"]), tmp / "plan0.log")
        procs["wm0"] = h.exec("c", [py, "-m", "services.world_model"],
                              env("world_model", "wm0", h.addr["a-c"]), tmp / "wm0.log")
        h.url, h.tmp, h.bus, h.procs, h.env = f"http://{h.addr['a']}:{HTTP}", tmp, bus, procs, env

        def ready():
            for name, p in procs.items():
                if p.poll() is not None:
                    raise AssertionError(f"{name} exited with {p.returncode}: "
                                         f"{(tmp / f'{name}.log').read_text()[-800:]}")
            try:
                s = httpx.get(h.url + "/healthz", timeout=3).json()["services"]
            except (httpx.HTTPError, ValueError):
                return False
            return all(s.get(k) for k in ("simulator", "planner", "world_model", "gateway"))

        until(ready, timeout=240, what="the stack on three hosts", every=0.5)
        yield h
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        h.destroy()


def _suite(url: str, suite_id: str) -> dict:
    return httpx.get(f"{url}/suites/{suite_id}", timeout=10).json()


def test_a_session_without_credentials_is_refused_from_another_host(hosts):
    probe = ("import sys, zenoh\nfrom l2s.net.bus import BusSettings\n"
             "u = sys.argv[1] or None\n"
             "pw = open(sys.argv[2]).read().strip() if sys.argv[2] else None\n"
             f"s = BusSettings(connect=['tcp/{hosts.addr['a-b']}:{ZPORT}'], user=u, password=pw)\n"
             "try:\n    zenoh.open(s.config()).close()\nexcept zenoh.ZError:\n    sys.exit(3)\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    wrong = hosts.tmp / "wrong.password"
    wrong.write_text("not-the-password\n")
    for user, pw, rc in (("", "", 3), ("tool", str(wrong), 3),
                         ("tool", str(hosts.bus / "tool.password"), 0)):
        got = subprocess.run(["ip", "netns", "exec", hosts.names["b"], sys.executable, "-c",
                              probe, user, pw], env=env, cwd=str(REPO), capture_output=True,
                             text=True, timeout=60)
        assert got.returncode == rc, (user, pw, got.stderr[-500:])


def test_suite_across_hosts_survives_a_10_s_link_cut(hosts):
    url = hosts.url
    r = httpx.post(f"{url}/suites", json={"settings": ["B125", "RL2"], "suite": "test",
                                          "n": 8, "seed": 11}, timeout=30)
    assert r.status_code == 202, r.text
    suite_id, total = r.json()["suite_id"], r.json()["runs"]
    until(lambda: _suite(url, suite_id)["progress"].get("finished", 0) >= 2, timeout=180,
          what="two finished runs before the cut")
    hosts.link(False)
    cut_at = time.time()
    try:
        # the gateway sees the simulator's host go: its runs are not lost meanwhile
        until(lambda: time.time() - cut_at >= 10.0, timeout=11, what="10 s of cut", every=0.2)
    finally:
        hosts.link(True)
    restored = time.time()
    st = until(lambda: (s := _suite(url, suite_id))["done"] and s, timeout=300,
               what="the suite done after the link came back", every=1.0)
    runs = httpx.get(f"{url}/runs", params={"suite_id": suite_id, "limit": 1000},
                     timeout=30).json()
    assert len(runs) == total and sum(st["progress"].values()) == total, st["progress"]
    details = [httpx.get(f"{url}/runs/{x['id']}", timeout=10).json() for x in runs]
    assert all(d["status"] in ("finished", "failed") and d["outcome"] for d in details)
    assert all(d["deliveries"] == 1 for d in details), [d["deliveries"] for d in details]
    # runs in flight across the cut may fail, clearly (their plans stopped coming): at most
    # the simulator's concurrency (8); the rest finish
    failed = [(d["setting"], d["reason"]) for d in details if d["status"] == "failed"]
    assert all(reason for _s, reason in failed), failed
    assert len(failed) <= 8, failed
    print(f"link cut 10 s; suite done {time.time() - restored:.1f} s after; failed: {failed}")
    # and the bus is whole again: one more run end to end
    one = httpx.post(f"{url}/scenarios", json={"setting": "RL2", "scenario": {
        "suite": "test", "seed": 12, "index": 0}}, timeout=30).json()["run_id"]
    end = until(lambda: (d := httpx.get(f"{url}/runs/{one}", timeout=10).json())["status"]
                in ("finished", "failed") and d, timeout=120, what="a run after the cut")
    assert end["status"] == "finished", end
    for name, p in hosts.procs.items():
        assert p.poll() is None, f"{name} exited"
