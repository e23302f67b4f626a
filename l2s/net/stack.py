"""The local stack: a Zenoh router in this process and the four services as child processes.

`l2s up` (the README's `make up`) runs it until Ctrl-C and restarts a child that dies, with
backoff (`Stack.supervise`); the integration tests use the same class to start, kill and
restart services themselves. Everything binds to 127.0.0.1; each child gets its
settings through environment variables and logs to its own file under `log_dir`.

`secure=True` (`l2s up --secure`): the router authenticates every session (user/password, one
user per replica, fresh passwords per start, files readable by the owner only) and enforces
the role table's access control (l2s/net/acl.py); the services then run in client mode, since
direct peer links would bypass the router. docs/security.md.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

from l2s.net import acl
from l2s.net.bus import open_router

SERVICES = ("simulator", "planner", "world_model", "gateway")
RESTART_MIN_S = 1.0        # first restart of a child that died; doubles per quick death
RESTART_MAX_S = 30.0       # longest wait between restarts
STABLE_S = 60.0            # a child up this long has its backoff reset


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][-300:] if lines else ""


class StackError(RuntimeError):
    """The local stack cannot start (a port in use, a service that exits at start-up)."""


def _require_free(port: int, what: str) -> None:
    with socket.socket() as s:
        # as the servers do: connections of a stack stopped moments ago (TIME_WAIT) don't count
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise StackError(f"{what} port {port} on 127.0.0.1 is in use ({exc.strerror}); "
                             "stop what holds it or choose another port "
                             "(l2s up --port / --zenoh-port)") from None


# the checkout (or install prefix) holding `services/`: the children run `-m services.<name>`
# from there, so they import this very tree
REPOSITORY = Path(__file__).resolve().parents[2]


@dataclass
class Stack:
    zenoh_port: int = 7447
    http_port: int = 8000
    db_path: str = "l2s.db"
    log_dir: str = "artifacts/logs"
    simulators: int = 1
    planners: int = 1
    world_model: bool = True
    checkpoint: str | None = None      # None: the world model's own default (the shipped one)
    api_token: str | None = None
    zenoh_mode: str = "peer"     # peers find each other through the router and connect directly
    extra_env: dict = field(default_factory=dict)
    secure: bool = False         # authenticated, access-controlled bus (clients only)
    tools: int = 1               # secure: read-only `tool` users tool0.. for the user's own sessions

    def __post_init__(self):
        self.router = None
        self.procs: dict[str, subprocess.Popen] = {}
        self.spawned_at: dict[str, float] = {}
        self.deaths: dict[str, int] = {}          # quick deaths in a row (the backoff)
        self.restart_due: dict[str, float] = {}   # replica -> when it is restarted
        self.stopping = False
        Path(self.log_dir).mkdir(parents=True, exist_ok=True)
        self.users: dict[str, acl.User] = {}
        self.bus_dir: Path | None = None
        if self.secure:
            self.zenoh_mode = "client"
            names = self.replicas() + [("tool", f"tool{i}") for i in range(self.tools)]
            self.users = {r: acl.User(r, s, r, secrets.token_urlsafe(24)) for s, r in names}

    def credentials(self, name: str) -> tuple[str, str]:
        """(user, password) of one of a secure stack's users (a replica id or tool0..)."""
        u = self.users[name]
        return u.name, u.password

    def _write_bus_config(self) -> None:
        if self.bus_dir is None:
            self.bus_dir = Path(tempfile.mkdtemp(prefix="l2s-bus-"))
            acl.write_bus_config(self.bus_dir, list(self.users.values()),
                                 [f"tcp/127.0.0.1:{self.zenoh_port}"])

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def env(self, replica: str) -> dict:
        env = dict(os.environ)
        env.update({
            "L2S_ZENOH_MODE": self.zenoh_mode,
            "L2S_ZENOH_CONNECT": f"tcp/127.0.0.1:{self.zenoh_port}",
            "L2S_ZENOH_LISTEN": "tcp/127.0.0.1:0" if self.zenoh_mode == "peer" else "",
            "L2S_REPLICA": replica, "L2S_DB": self.db_path,
            "L2S_HOST": "127.0.0.1", "L2S_PORT": str(self.http_port),
            "L2S_PLANNER_THREADS": "1",
            "L2S_TORCH_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1",
        })
        for k in ("L2S_ZENOH_USER", "L2S_ZENOH_PASSWORD", "L2S_ZENOH_PASSWORD_FILE"):
            env.pop(k, None)
        if self.secure:
            env["L2S_ZENOH_USER"] = replica
            env["L2S_ZENOH_PASSWORD_FILE"] = str(self.bus_dir / f"{replica}.password")
        if self.checkpoint is not None:
            env["L2S_CHECKPOINT"] = self.checkpoint
        if self.api_token:
            env["L2S_API_TOKEN"] = self.api_token
        else:
            env.pop("L2S_API_TOKEN", None)
        env.update(self.extra_env)
        return env

    def replicas(self) -> list[tuple[str, str]]:
        out = [("simulator", f"sim{i}") for i in range(self.simulators)]
        out += [("planner", f"plan{i}") for i in range(self.planners)]
        if self.world_model:
            out.append(("world_model", "wm0"))
        out.append(("gateway", "gw0"))
        return out

    def start(self) -> "Stack":
        _require_free(self.http_port, "gateway (HTTP)")
        _require_free(self.zenoh_port, "Zenoh router")
        self.start_router()
        for service, replica in self.replicas():
            self.spawn(service, replica)
        return self

    def start_router(self) -> None:
        """The Zenoh router, in this process (also to bring it back after `stop_router`)."""
        if self.router is None:
            if self.secure:
                self._write_bus_config()
                self.router = open_router([f"tcp/127.0.0.1:{self.zenoh_port}"],
                                          list(self.users.values()),
                                          str(self.bus_dir / "users.txt"))
            else:
                self.router = open_router([f"tcp/127.0.0.1:{self.zenoh_port}"])

    def stop_router(self) -> None:
        """A router outage (drills, the soak): the services must notice and recover."""
        if self.router is not None:
            self.router.close()
            self.router = None

    def spawn(self, service: str, replica: str) -> subprocess.Popen:
        log = open(Path(self.log_dir) / f"{replica}.log", "ab")
        proc = subprocess.Popen([sys.executable, "-m", f"services.{service}"], env=self.env(replica),
                                stdout=log, stderr=subprocess.STDOUT,
                                cwd=str(REPOSITORY))
        self.procs[replica] = proc
        self.spawned_at[replica] = time.time()
        return proc

    def supervise(self, say=print) -> list[str]:
        """Restart children that exited on their own (`l2s up` calls this every tick): each
        waits RESTART_MIN_S, doubled per death that came within STABLE_S of its start, at
        most RESTART_MAX_S; each death and restart is said (stdout) and written to the
        child's log. Returns the replicas restarted now. Tests that kill and respawn a
        replica themselves do not call it."""
        if self.stopping:
            return []
        now, restarted = time.time(), []
        services = dict((r, s) for s, r in self.replicas())
        for replica, proc in list(self.procs.items()):
            if proc.poll() is None or replica not in services:
                continue
            if replica not in self.restart_due:
                quick = now - self.spawned_at.get(replica, now) < STABLE_S
                self.deaths[replica] = self.deaths.get(replica, 0) + 1 if quick else 1
                delay = min(RESTART_MIN_S * 2 ** (self.deaths[replica] - 1), RESTART_MAX_S)
                self.restart_due[replica] = now + delay
                self._note(replica, f"{replica} exited with {proc.returncode}; restarting in "
                                    f"{delay:.0f} s (death {self.deaths[replica]} in a row)", say)
            elif now >= self.restart_due[replica]:
                del self.restart_due[replica]
                new = self.spawn(services[replica], replica)
                self._note(replica, f"{replica} restarted (pid {new.pid})", say)
                restarted.append(replica)
        return restarted

    def _note(self, replica: str, text: str, say) -> None:
        say(f"supervisor: {text}")
        row = {"ts": round(time.time(), 4), "level": "warning", "service": "supervisor",
               "replica": replica, "event": "supervisor", "message": text}
        try:
            with open(Path(self.log_dir) / f"{replica}.log", "a") as log:
                log.write(json.dumps(row) + "\n")
        except OSError:
            pass

    def kill(self, replica: str, sig: int = signal.SIGKILL) -> None:
        proc = self.procs.get(replica)
        if proc and proc.poll() is None:
            proc.send_signal(sig)
            proc.wait(timeout=15)

    def restart(self, replica: str) -> None:
        service = dict((r, s) for s, r in self.replicas())[replica]
        self.kill(replica, signal.SIGTERM)
        self.spawn(service, replica)

    def health(self) -> dict | None:
        try:
            with urllib.request.urlopen(self.url + "/healthz", timeout=2.0) as resp:
                return json.loads(resp.read())
        except (OSError, ValueError):
            return None

    def wait_ready(self, timeout: float = 120.0, require=None) -> dict:
        """Until /healthz lists the wanted replicas (default: everything started)."""
        want = require or {}
        if not want:
            for service, replica in self.replicas():
                want.setdefault(service, set()).add(replica)
        deadline = time.time() + timeout
        last = None
        while time.time() < deadline:
            last = self.health()
            if last and all(set(last["services"].get(s, [])) >= set(r) for s, r in want.items()):
                return last
            for replica, proc in self.procs.items():
                if proc.poll() is not None and replica in {r for rs in want.values() for r in rs}:
                    raise StackError(f"{replica} exited with {proc.returncode} at start-up: "
                                     f"{_last_line(Path(self.log_dir) / f'{replica}.log')} "
                                     f"(log: {self.log_dir}/{replica}.log)")
            time.sleep(0.3)
        raise TimeoutError(f"stack not ready after {timeout} s; last health: {last}")

    def stop(self) -> None:
        self.stopping = True
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.time() + 15
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(deadline - time.time(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.stop_router()
        if self.bus_dir is not None:
            shutil.rmtree(self.bus_dir, ignore_errors=True)
            self.bus_dir = None


def run_until_interrupted(stack: Stack) -> int:
    stop = {"flag": False}

    def handler(_signum, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    stack.start()
    try:
        health = stack.wait_ready(timeout=180.0)
        print(f"l2s is up: {stack.url}  (API docs at {stack.url}/docs, Ctrl-C to stop)", flush=True)
        print(f"services: {json.dumps(health['services'])}", flush=True)
        print("pids: " + json.dumps({r: p.pid for r, p in stack.procs.items()}), flush=True)
        while not stop["flag"]:
            stack.supervise(lambda text: print(text, flush=True))   # a dead child comes back
            time.sleep(0.2)
    finally:
        print("stopping ...", flush=True)
        stack.stop()
        print("stopped", flush=True)
    return 0
