"""Peer planners for `l2s bench peers`: other people's planners, driven closed-loop on the same
CommonRoad files as l2s and judged by the same CommonRoad verdict (`CommonRoadJudge`).

Each peer is one adapter module written against the peer's public API; nothing of the peer's
code is copied. Peers are an optional extra (`pip install -e .[peers]`): importing an adapter
whose package is missing raises `PeerUnavailable` with the command that installs it.
"""
from __future__ import annotations

import importlib

INSTALL = "pip install -e '.[peers]'"
# peer name -> (adapter module, the distribution it drives, the module it imports)
PEERS = {
    "reactive": ("l2s.tools.peers.reactive", "commonroad-reactive-planner==2025.1",
                 "commonroad_rp"),
}


class PeerUnavailable(RuntimeError):
    """The peer's package is not installed (or not importable)."""


def load_peer(name: str):
    """The adapter module of peer `name` (it has `NAME`, `VERSION` and `run_file`)."""
    if name not in PEERS:
        raise ValueError(f"--peer: unknown peer {name!r}; choose one of {', '.join(PEERS)}")
    module, dist, package = PEERS[name]
    try:
        importlib.import_module(package)
    except ImportError as exc:
        raise PeerUnavailable(
            f"peer {name!r} needs {dist}, which is not installed ({exc}); install the "
            f"optional extra with: {INSTALL}") from None
    return importlib.import_module(module)
