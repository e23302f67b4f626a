"""`python -m l2s.net.router [CONFIG]`: l2s's own Zenoh router, for images and machines that cannot pull
the `eclipse/zenoh` image or install the zenohd binary (PyPI ships none; the Python package's
router mode routes like it for l2s's traffic).

Settings (environment):
  L2S_ZENOH_LISTEN  comma-separated endpoints (default tcp/0.0.0.0:7447, unless the config
                    file below names its own listen endpoints)
  L2S_ZENOH_CONFIG  optional path of a Zenoh JSON5 config file, loaded first: how
                    authentication (usrpwd) and access control are switched on by
                    configuration alone. Mode is always router; multicast scouting is off
                    unless the file says otherwise.
A CONFIG argument is the same as L2S_ZENOH_CONFIG (`l2s bus-config` writes one with
authentication and access control; the multi-host test runs the router so).
`python -m l2s.net.router --probe` exits 0 when the first TCP listen endpoint accepts a
connection on this host (the container healthcheck).
Imports only zenoh and the standard library, so the router image stays small.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import sys
import threading
import time

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


class RouterConfigError(ValueError):
    """A bad L2S_ZENOH_* setting for the router; the message names it and why."""


def _split(value: str) -> list[str]:
    return [e.strip() for e in value.split(",") if e.strip()]


def listen_endpoints(config=None) -> list[str]:
    """The endpoints the router listens on: $L2S_ZENOH_LISTEN, else the config file's, else
    the default."""
    env = _split(os.environ.get("L2S_ZENOH_LISTEN", ""))
    if env:
        return env
    if config is not None:
        import zenoh

        mine = json.loads(config.get_json("listen/endpoints"))
        if mine != json.loads(zenoh.Config().get_json("listen/endpoints")) and mine:
            return mine if isinstance(mine, list) else list(mine.get("router", []))
    return [DEFAULT_LISTEN]


def build_config(path: str | None = None):
    """The router's zenoh.Config from the optional file (`path`, else $L2S_ZENOH_CONFIG)
    plus the environment."""
    import zenoh

    named = f"config {path!r}" if path is not None else None
    path = (path if path is not None else os.environ.get("L2S_ZENOH_CONFIG", "")).strip()
    named = named or f"L2S_ZENOH_CONFIG={path!r}"
    if path:
        if not os.path.isfile(path):
            raise RouterConfigError(f"{named}: no such file")
        try:
            config = zenoh.Config.from_file(path)
        except zenoh.ZError as exc:
            raise RouterConfigError(f"{named}: not a valid Zenoh JSON5 "
                                    f"config: {str(exc).split(' at /')[0]}") from None
    else:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    endpoints = listen_endpoints(config if path else None)
    for e in endpoints:
        if "/" not in e:
            raise RouterConfigError(f"L2S_ZENOH_LISTEN: {e!r} is not an endpoint "
                                    "(expected PROTO/ADDRESS, e.g. tcp/0.0.0.0:7447)")
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("listen/endpoints", json.dumps(endpoints))
    return config, endpoints


def _log(event: str, **fields) -> None:
    print(json.dumps({"ts": round(time.time(), 3), "service": "router", "event": event,
                      **fields}), flush=True)


def probe(timeout: float = 3.0) -> int:
    """0 when the first tcp listen endpoint accepts a connection here, else 1."""
    tcp = [e for e in listen_endpoints() if e.startswith("tcp/")]
    if not tcp:
        return 1
    host, _, port = tcp[0][4:].rpartition(":")
    host = host.strip("[]")
    host = "127.0.0.1" if host in ("0.0.0.0", "", "::") else host
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return 0
    except (OSError, ValueError):
        return 1


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--probe"]:
        return probe()
    if len(argv) > 1 or (argv and argv[0].startswith("-")):
        print("usage: python -m l2s.net.router [CONFIG.json5 | --probe]", file=sys.stderr)
        return 2
    path = argv[0] if argv else None
    import zenoh

    stop = threading.Event()   # before the session opens: a SIGTERM once it listens is clean
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        config, endpoints = build_config(path)
        session = zenoh.open(config)
    except (RouterConfigError, zenoh.ZError) as exc:
        _log("startup_failed", level="error", error=str(exc).split(" at /")[0])
        return 2
    _log("router_started", listen=endpoints, zid=str(session.info.zid()),
         config=path or os.environ.get("L2S_ZENOH_CONFIG") or None)
    try:
        while not stop.wait(3600):
            pass
    finally:
        session.close()
        _log("router_stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
