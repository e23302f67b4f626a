"""Zenoh plumbing shared by the four services: settings, session, liveliness, safe handlers,
structured logs and a clean shutdown on SIGTERM/SIGINT.

Settings come from environment variables (one place, documented in docs/services.md):
  L2S_ZENOH_MODE     client (default) | peer | router
  L2S_ZENOH_CONNECT  comma-separated endpoints (default tcp/127.0.0.1:7447)
  L2S_ZENOH_LISTEN   comma-separated endpoints (default none)
  L2S_REPLICA        replica id of this process (default <hostname>-<pid>)
  L2S_LOG_LEVEL      debug | info (default) | warning | error
  L2S_ZENOH_USER     user name on an authenticated bus (docs/security.md; default none)
  L2S_ZENOH_PASSWORD_FILE  a file holding that user's password (or L2S_ZENOH_PASSWORD itself)
Multicast scouting is always off: peers are found through the explicit endpoints. The
password is never logged nor shown in a settings' repr.
"""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import zenoh

from l2s.net import wire
from l2s.net.messages import REPLICA_RE, check_replica, check_run_id

LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40}
PREFIX = "l2s"
SLOW_CALL_S = 0.25          # a bus call that held its thread longer is logged (slow_bus_call)


class SettingError(ValueError):
    """A bad L2S_* environment variable; the message names it and says what it must be."""


def env_number(name: str, default, kind=float, minimum=None, maximum=None):
    """An int or float setting from the environment, checked: `name=raw: expected ...`."""
    raw = os.environ.get(name, "").strip()
    if not raw:
        return kind(default)
    try:
        value = kind(raw)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise SettingError(f"{name}={raw!r}: expected {what}") from None
    if not math.isfinite(value) or (minimum is not None and value < minimum):
        raise SettingError(f"{name}={raw!r}: must be a finite number >= {minimum}")
    if maximum is not None and value > maximum:
        raise SettingError(f"{name}={raw!r}: must be <= {maximum}")
    return value


def startup_failed(service: str, exc: BaseException, bus: "Bus | None" = None) -> None:
    """A service that cannot start says why in one log line and exits with status 2
    (its Zenoh session closed first, or the process would hang at exit)."""
    error = f"{type(exc).__name__}: {exc}"
    if isinstance(exc, zenoh.ZError):
        user = os.environ.get("L2S_ZENOH_USER", "").strip()
        error = (f"cannot open a Zenoh session (L2S_ZENOH_MODE="
                 f"{os.environ.get('L2S_ZENOH_MODE', 'client')!r}, L2S_ZENOH_CONNECT="
                 f"{os.environ.get('L2S_ZENOH_CONNECT', 'tcp/127.0.0.1:7447')!r}"
                 + (f", L2S_ZENOH_USER={user!r}: a router that refuses these credentials "
                    "looks the same as no router" if user else "")
                 + f"): {str(exc).split(' at /')[0]}")
    replica = bus.replica if bus is not None else os.environ.get("L2S_REPLICA", "-")
    Logger(service, replica)("startup_failed", level="error", error=error)
    if bus is not None:
        bus.close()
    sys.exit(2)


@dataclass
class BusSettings:
    mode: str = "client"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=list)
    user: str | None = None
    password: str | None = field(default=None, repr=False)

    @staticmethod
    def from_env() -> "BusSettings":
        mode = os.environ.get("L2S_ZENOH_MODE", "client")
        if mode not in ("client", "peer", "router"):
            raise SettingError(f"L2S_ZENOH_MODE={mode!r}: must be client, peer or router")
        split = lambda v: [e.strip() for e in v.split(",") if e.strip()]  # noqa: E731
        user, password = credentials_from_env()
        return BusSettings(mode=mode,
                           connect=split(os.environ.get("L2S_ZENOH_CONNECT", "tcp/127.0.0.1:7447")),
                           listen=split(os.environ.get("L2S_ZENOH_LISTEN", "")),
                           user=user, password=password)

    def config(self) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("scouting/multicast/enabled", "false")
        if self.connect and self.mode != "router":
            c.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            c.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.user:
            c.insert_json5("transport/auth/usrpwd",
                           json.dumps({"user": self.user, "password": self.password or ""}))
        return c


def credentials_from_env() -> tuple[str | None, str | None]:
    """(user, password) from L2S_ZENOH_USER and L2S_ZENOH_PASSWORD_FILE / L2S_ZENOH_PASSWORD;
    (None, None) when no user is set (an open bus)."""
    user = os.environ.get("L2S_ZENOH_USER", "").strip()
    path = os.environ.get("L2S_ZENOH_PASSWORD_FILE", "").strip()
    password = os.environ.get("L2S_ZENOH_PASSWORD", "")
    if not user:
        if path or password:
            raise SettingError("L2S_ZENOH_PASSWORD(_FILE) is set but L2S_ZENOH_USER is not")
        return None, None
    if path:
        try:
            password = Path(path).read_text().strip()
        except OSError as exc:
            raise SettingError(f"L2S_ZENOH_PASSWORD_FILE={path!r}: cannot read it "
                               f"({exc.strerror})") from None
    if not password:
        raise SettingError(f"L2S_ZENOH_USER={user!r}: no password (set "
                           "L2S_ZENOH_PASSWORD_FILE or L2S_ZENOH_PASSWORD)")
    return user, password


def open_router(listen: list[str], users: list | None = None,
                dictionary_file: str | None = None) -> zenoh.Session:
    """A Python session in router mode: the local stack's hub (no router binary on PyPI).
    With `users` (l2s.net.acl.User) the router authenticates every session against
    `dictionary_file` and enforces the role table's access control (l2s/net/acl.py)."""
    if not users:
        return zenoh.open(BusSettings(mode="router", connect=[], listen=listen).config())
    from l2s.net.acl import router_config

    return zenoh.open(zenoh.Config.from_json5(json.dumps(
        router_config(users, listen, dictionary_file))))


def run_service(service: str, build: Callable[["Bus"], object],
                prepare: Callable[[], None] | None = None) -> None:
    """The common main of the Zenoh services: check settings and build (`prepare`, then the
    bus, then `build(bus)`; any failure is one startup_failed line and exit 2), then serve
    until SIGTERM/SIGINT with the session closed at the end."""
    bus = None
    try:
        if prepare is not None:
            prepare()
        bus = Bus(service)
        svc = build(bus)
    except (ValueError, OSError, RuntimeError, zenoh.ZError) as exc:
        startup_failed(service, exc, bus)
    bus.announce()
    bus.install_signal_handlers()
    try:
        svc.run_forever()
    finally:
        bus.close()


class Logger:
    def __init__(self, service: str, replica: str):
        self.service, self.replica = service, replica
        self.level = LEVELS.get(os.environ.get("L2S_LOG_LEVEL", "info").lower(), 20)
        self._lock = threading.Lock()

    def __call__(self, event: str, level: str = "info", **fields) -> None:
        if LEVELS.get(level, 20) < self.level:
            return
        row = {"ts": round(time.time(), 4), "level": level, "service": self.service,
               "replica": self.replica, "event": event, **fields}
        with self._lock:
            print(json.dumps(row, default=str), file=sys.stderr, flush=True)


class Bus:
    """One Zenoh session per process, with everything declared on it undeclared at close."""

    def __init__(self, service: str, settings: BusSettings | None = None,
                 replica: str | None = None):
        self.service = service
        self.replica = replica or os.environ.get("L2S_REPLICA") or \
            f"{socket.gethostname()}-{os.getpid()}"
        if not REPLICA_RE.fullmatch(self.replica):
            raise SettingError(f"L2S_REPLICA={self.replica!r}: use 1-64 letters, digits, '_', "
                               "'.' or '-' (it is one chunk of Zenoh key expressions)")
        self.log = Logger(service, self.replica)
        self.settings = settings or BusSettings.from_env()
        self.session = zenoh.open(self.settings.config())
        self._declared: list = []
        self._publishers: dict[str, object] = {}
        self._closed = False
        self.stop = threading.Event()
        self.token = None
        self.log("started", mode=self.settings.mode, connect=self.settings.connect,
                 user=self.settings.user)

    def announce(self) -> None:
        """Declare the liveliness token: only once the service is subscribed and ready (a
        world model still loading its checkpoint must not be handed runs)."""
        if self.token is None:
            self.token = self.session.liveliness().declare_token(
                self.alive_key(self.service, self.replica))

    @staticmethod
    def alive_key(service: str, replica: str = "*") -> str:
        return f"{PREFIX}/alive/{service}/{replica}"

    # -------------------------------------------------------------- handlers
    def subscribe(self, key: str, handler: Callable[[str, dict], None],
                  expect: str | tuple | None = None) -> None:
        """Decode each sample; a malformed one is logged and dropped, never raised."""
        def on_sample(sample):
            key_expr = str(sample.key_expr)
            try:
                msg = wire.decode(sample.payload.to_bytes(), expect)
            except wire.WireError as exc:
                self.log("dropped_message", level="warning", key=key_expr, reason=str(exc))
                return
            t0 = time.monotonic()
            try:
                handler(key_expr, msg)
            except wire.WireError as exc:      # a reader refused it (a bad run id, a field)
                self.log("dropped_message", level="warning", key=key_expr, reason=str(exc))
            except Exception as exc:  # a bad message must not kill the subscriber
                self.log("handler_error", level="error", key=key_expr,
                         error=f"{type(exc).__name__}: {exc}")
            self._note_slow("callback", key_expr, t0)

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _note_slow(self, op: str, key: str, t0: float) -> None:
        """Log a bus call that held its thread for over `SLOW_CALL_S`: a callback that
        blocks stalls every message behind it on that link, and a BLOCK publish that waits
        means a peer is not reading; either shows up here with its key before it shows up
        as a peer's timeout."""
        took = time.monotonic() - t0
        if took > SLOW_CALL_S:
            self.log("slow_bus_call", level="warning", op=op, key=key, ms=round(took * 1e3, 1))

    def queryable(self, key: str, handler: Callable[[str, dict | None], bytes]) -> None:
        """handler(key, decoded payload or None) -> reply bytes; errors become error replies.
        A reply to a wildcard query (`l2s/sim/*/results`) carries this queryable's own key,
        which names the replica: the router's access control lets a replica answer only under
        its own keys, so the querier knows who answered (l2s/net/acl.py)."""
        concrete = "*" not in key

        def on_query(query):
            key_expr = str(query.key_expr)
            t0 = time.monotonic()
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                msg = wire.decode(payload) if payload else None
                query.reply(key if concrete else query.key_expr, handler(key_expr, msg))
            except wire.WireError as exc:
                self.log("dropped_query", level="warning", key=key_expr, reason=str(exc))
                _reply_err(query, str(exc))
            except Exception as exc:
                self.log("query_error", level="error", key=key_expr,
                         error=f"{type(exc).__name__}: {exc}")
                _reply_err(query, f"{type(exc).__name__}: {exc}")
            self._note_slow("query_handler", key_expr, t0)

        self._declared.append(self.session.declare_queryable(key, on_query))

    def publish(self, key: str, payload: bytes) -> None:
        """Reliable delivery for the closed loop: congestion control BLOCK (default is DROP);
        express, so a message leaves at once instead of waiting to be batched with others."""
        t0 = time.monotonic()
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            self._publishers[key] = pub
            if len(self._publishers) > 4096:       # per-run keys: keep the cache bounded
                old_key = next(iter(self._publishers))
                self._publishers.pop(old_key).undeclare()
            self._note_slow("declare_publisher", key, t0)
        t1 = time.monotonic()
        pub.put(payload)
        self._note_slow("put", key, t1)

    def forget_publishers(self, prefix: str) -> None:
        for k in [k for k in self._publishers if k.startswith(prefix)]:
            self._publishers.pop(k).undeclare()

    def query(self, key: str, payload: bytes | None = None, timeout: float = 2.0,
              keyed: bool = False) -> list:
        """Replies' payloads (errors skipped, logged); `keyed`: (reply key, payload) pairs.
        No consolidation: a wildcard query (the gateway polling `l2s/sim/*/results`) needs
        every replica's reply, and Zenoh's default keeps one reply per key expression."""
        out = []
        for rep in self.session.get(key, payload=payload, timeout=timeout,
                                    consolidation=zenoh.ConsolidationMode.NONE):
            if rep.ok is not None:
                data = rep.ok.payload.to_bytes()
                out.append((str(rep.ok.key_expr), data) if keyed else data)
            else:
                self.log("query_reply_error", level="warning", key=key,
                         error=rep.err.payload.to_bytes().decode(errors="replace"))
        return out

    def alive(self, service: str, timeout: float = 1.0) -> list[str]:
        """Replica ids of a service that hold a liveliness token right now."""
        out = []
        for rep in self.session.liveliness().get(self.alive_key(service), timeout=timeout):
            if rep.ok is not None:
                out.append(str(rep.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(set(out))

    def bus_problem(self) -> str | None:
        """Why this session cannot reach the bus it was configured for (None: it can).
        A client or peer with connect endpoints needs a router: peers that reached each
        other directly keep working without it, but nothing new can join, so the stack
        is degraded (what /healthz reports)."""
        if self._closed:
            return "session closed"
        if self.settings.mode == "router" or not self.settings.connect:
            return None
        try:
            routers = self.session.info.routers_zid()
        except Exception as exc:
            return f"session info unavailable: {type(exc).__name__}"
        return None if routers else f"no router connected ({', '.join(self.settings.connect)})"

    def watch_alive(self, service: str, callback: Callable[[str, bool], None]) -> None:
        def on_sample(sample):
            replica = str(sample.key_expr).rsplit("/", 1)[-1]
            callback(replica, sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(self.session.liveliness().declare_subscriber(
            self.alive_key(service), on_sample, history=True))

    # --------------------------------------------------------------- lifecycle
    def install_signal_handlers(self) -> None:
        def handler(signum, _frame):
            self.log("signal", signal=signal.Signals(signum).name)
            self.stop.set()

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for ent in self._declared + list(self._publishers.values()):
            try:
                ent.undeclare()
            except Exception:
                pass
        try:
            if self.token is not None:
                self.token.undeclare()
        except Exception:
            pass
        self.session.close()
        self.log("stopped")


def _reply_err(query, text: str) -> None:
    """An error reply that cannot raise in Zenoh's callback (the querier may be gone)."""
    try:
        query.reply_err(text[:2000].encode())
    except Exception:
        pass


def run_keys(run_id: str = "*", sender: str = "*") -> dict[str, str]:
    """Per-run topics (proto/topics.md): `l2s/run/<run>/<topic>/<sender>`. The last chunk is
    the publishing replica, so on a secure bus the router binds it to the sender's user
    (l2s/net/acl.py) and a subscriber knows who sent what; subscribe with `sender="*"`.
    `run_id` and `sender` are checked (a run id / replica name, or "*") before a key is
    built from them (WireError otherwise)."""
    if run_id != "*":
        check_run_id(run_id)
    if sender != "*":
        check_replica(sender)
    base = f"{PREFIX}/run/{run_id}"
    return {k: f"{base}/{k}/{sender}" for k in ("scene", "observation", "goal", "plan",
                                                "candidates", "result")}


def run_key_parts(key: str) -> tuple[str, str, str]:
    """(run id, topic, sender) of a concrete per-run key; ValueError for any other key."""
    parts = key.split("/")
    if len(parts) != 5 or parts[:2] != [PREFIX, "run"] or "*" in key:
        raise ValueError(f"not a per-run key: {key!r}")
    return parts[2], parts[3], parts[4]


def sim_keys(replica: str = "*") -> dict[str, str]:
    if replica != "*":
        check_replica(replica, "simulator")
    base = f"{PREFIX}/sim/{replica}"
    return {"start": f"{base}/start", "results": f"{base}/results", "ack": f"{base}/ack",
            "scene": f"{base}/scene"}
