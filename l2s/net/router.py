"""`python -m l2s.net.router CONFIG`: a Zenoh router from a config file (`l2s bus-config`
writes one with authentication and access control), until SIGTERM or SIGINT.

For hosts without the zenohd binary (none is on PyPI): the multi-host test runs it in a
network namespace, and a container may run it the same way (docs/security.md).
"""
from __future__ import annotations

import json
import signal
import sys
import threading

import zenoh


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m l2s.net.router CONFIG.json5", file=sys.stderr)
        return 2
    try:
        config = zenoh.Config.from_file(argv[0])
    except (OSError, zenoh.ZError) as exc:
        print(f"l2s router: cannot read {argv[0]}: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        router = zenoh.open(config)
    except zenoh.ZError as exc:
        print(json.dumps({"event": "startup_failed", "error": str(exc).split(" at /")[0]}),
              file=sys.stderr, flush=True)
        return 2
    print(json.dumps({"event": "router_started", "zid": str(router.info.zid())}),
          file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
