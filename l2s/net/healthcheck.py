"""Container healthcheck: `python -m l2s.net.healthcheck <service>` exits 0 when this
container's service holds its liveliness token (the gateway: when /healthz answers)."""
from __future__ import annotations

import os
import socket
import sys
import urllib.request


def main(argv=None) -> int:
    argv = argv if argv is not None else sys.argv[1:]
    if len(argv) != 1:
        print("usage: python -m l2s.net.healthcheck <simulator|planner|world_model|gateway>",
              file=sys.stderr)
        return 2
    service = argv[0]
    if service == "gateway":
        port = os.environ.get("L2S_PORT", "8000")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=3) as r:
                return 0 if r.status == 200 else 1
        except OSError:
            return 1
    import zenoh  # noqa: F401  (after the cheap path)

    from l2s.net.bus import Bus, BusSettings
    from l2s.net.peers import PeerView

    replica = os.environ.get("L2S_REPLICA") or socket.gethostname()
    mine = lambda ids: any(r == replica or r.startswith(replica) for r in ids)  # noqa: E731
    bus = Bus("healthcheck", BusSettings.from_env(), replica=f"probe-{os.getpid()}")
    try:   # the liveliness events, not one get (a get can miss a live token: l2s/net/peers.py)
        alive = PeerView(bus, (service,), reconcile_s=0).wait_for(service, 3.0, accept=mine)
    finally:
        bus.close()
    return 0 if mine(alive) else 1


if __name__ == "__main__":
    sys.exit(main())
