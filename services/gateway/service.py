"""The gateway process: the HTTP API (uvicorn), its SQLite store, and the Zenoh side
(dispatching runs to simulators, pulling results, liveliness for /healthz)."""
from __future__ import annotations

import sqlite3

import uvicorn
import zenoh

from l2s.net.bus import Bus, SettingError, startup_failed
from l2s.net.peers import PeerView
from services.gateway.app import create_app
from services.gateway.dispatch import Dispatcher
from services.gateway.live import LiveHub
from services.gateway.metrics import Metrics
from services.gateway.routers.health import SERVICES
from services.gateway.settings import Settings
from services.gateway.storage import Storage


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
    # one liveliness view for /healthz and the dispatcher (docs/services.md, l2s/net/peers.py)
    peers = PeerView(bus, SERVICES)
    dispatcher = Dispatcher(bus, storage, metrics, settings.sim_capacity, peers=peers)
    live = LiveHub(bus, storage)
    app = create_app(settings, storage, metrics, peers.alive, live, bus_status=bus.bus_problem)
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
