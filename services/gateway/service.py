"""The gateway process: the HTTP API (uvicorn), its SQLite store, and the Zenoh side
(dispatching runs to simulators, pulling results, liveliness for /healthz)."""
from __future__ import annotations

import sqlite3
import threading
import time

import uvicorn
import zenoh

from l2s.net.bus import Bus, SettingError, startup_failed
from services.gateway.app import create_app
from services.gateway.dispatch import Dispatcher
from services.gateway.live import LiveHub
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage


class AliveCache:
    """Liveliness answers for /healthz, refreshed at most once a second."""

    def __init__(self, bus: Bus):
        self.bus, self.cache, self.lock = bus, {}, threading.Lock()

    def __call__(self, service: str) -> list[str]:
        now = time.time()
        with self.lock:
            hit = self.cache.get(service)
            if hit and now - hit[0] < 1.0:
                return hit[1]
        ids = self.bus.alive(service, timeout=0.5)
        with self.lock:
            self.cache[service] = (now, ids)
        return ids


def main() -> None:
    bus = None
    try:
        settings = Settings.from_env()
        bus = Bus("gateway")
        storage = Storage(settings.db_path)
    except sqlite3.Error as exc:
        startup_failed("gateway", SettingError(f"L2S_DB={settings.db_path!r}: {exc}"), bus)
    except (ValueError, OSError, zenoh.ZError) as exc:
        startup_failed("gateway", exc, bus)
    metrics = Metrics()
    dispatcher = Dispatcher(bus, storage, metrics, settings.sim_capacity)
    live = LiveHub(bus, storage)
    app = create_app(settings, storage, metrics, AliveCache(bus), live)
    dispatcher.start()
    bus.announce()
    bus.log("listening", url=f"http://{settings.host}:{settings.port}", db=settings.db_path)
    server = uvicorn.Server(uvicorn.Config(app, host=settings.host, port=settings.port,
                                           log_level="warning", access_log=False,
                                           timeout_graceful_shutdown=3))   # open viewer streams
    try:
        server.run()          # handles SIGTERM/SIGINT itself and returns
    finally:
        bus.stop.set()
        dispatcher.thread.join(timeout=5.0)
        live.close()
        bus.close()
        storage.close()
