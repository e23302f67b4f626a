"""Which replicas of the other services are alive, as this process sees them, and how long
to wait for one that is missing.

The view is built from liveliness *subscribers* (history on): the router and the peers push
every token's declaration and withdrawal (a process that exits, is killed, or stops answering
for a lease loses its token), so the view follows the processes by itself, also after a stall
or a router outage, with no polling. A liveliness *get* is no snapshot to trust: on an idle
local stack (Zenoh 1.10.2) gets returned in ~1 ms without replicas that were up, in 9 of 160
from a peer-mode session, 2 of 160 from a client and 14 of 30 of the gateway's /healthz
polls (once without the gateway's own token), while a subscriber in the same process saw
every replica every time; where inside Zenoh the get ends early was not pinned down (it
ends when every face has sent its final answer, which can evidently precede token replies).
Gets are used here only to add: every `RECONCILE_S` one get per service adds
replicas the events may have missed. Such an addition is provisional: it lapses unless a get
sees the replica again within `SOFT_TTL_S` (an event confirms or withdraws it for good), and a
replica withdrawn after that get started is not revived by it.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

RECONCILE_S = 2.0
SOFT_TTL_S = 3 * RECONCILE_S + 1.0


class PeerView:
    def __init__(self, bus, services, reconcile_s: float = RECONCILE_S):
        self.bus = bus
        self.services = tuple(services)
        self.cond = threading.Condition()
        self.alive_sets: dict[str, set[str]] = {s: set() for s in self.services}
        self.withdrawn_at: dict[tuple[str, str], float] = {}
        self.soft: dict[tuple[str, str], float] = {}     # added by a get: last time seen
        for service in self.services:
            bus.watch_alive(service, lambda r, up, s=service: self._event(s, r, up))
        self.reconcile_s = reconcile_s
        self._thread = None
        if reconcile_s and isinstance(getattr(bus, "stop", None), threading.Event):
            self._thread = threading.Thread(target=self._reconcile_loop, daemon=True,
                                            name="peer-view")
            self._thread.start()

    def _event(self, service: str, replica: str, up: bool) -> None:
        with self.cond:
            self.soft.pop((service, replica), None)
            if up:
                self.alive_sets[service].add(replica)
            else:
                self.alive_sets[service].discard(replica)
                self.withdrawn_at[(service, replica)] = time.monotonic()
            self.cond.notify_all()

    def alive(self, service: str) -> list[str]:
        with self.cond:
            return sorted(self.alive_sets.get(service, ()))

    def alive_since(self, service: str, since: float, replica: str | None = None) -> bool:
        """Whether `replica` (any replica of `service` when None) is alive now and has not
        been withdrawn since `since` (time.monotonic()): a peer that restarted under the
        same replica id in the meantime has lost what it was working on."""
        with self.cond:
            live = self.alive_sets.get(service, set())
            names = [replica] if replica is not None else live
            return any(r in live and self.withdrawn_at.get((service, r), -1.0) < since
                       for r in names)

    def wait_for(self, service: str, timeout: float, stop: threading.Event | None = None,
                 accept: Callable[[list[str]], bool] = bool) -> list[str]:
        """The live replicas of `service` once `accept(them)` holds, or what is alive when
        `timeout` runs out (a get is tried once before giving up)."""
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            ids = self.alive(service)
            if accept(ids):
                return ids
            left = deadline - time.monotonic()
            if left <= 0 or (stop is not None and stop.is_set()):
                self.reconcile(service)
                return self.alive(service)
            with self.cond:
                self.cond.wait(min(left, 0.25))

    def reconcile(self, service: str) -> None:
        started = time.monotonic()
        try:
            found = self.bus.alive(service, timeout=0.5)
        except Exception:          # a closed or lost session: the events stay the truth
            return
        now = time.monotonic()
        with self.cond:
            for replica in found:
                key = (service, replica)
                if self.withdrawn_at.get(key, -1.0) >= started:
                    continue
                if key in self.soft:
                    self.soft[key] = now
                elif replica not in self.alive_sets[service]:
                    self.alive_sets[service].add(replica)
                    self.soft[key] = now
                    self.cond.notify_all()
            for key, seen in list(self.soft.items()):
                if key[0] == service and now - seen > SOFT_TTL_S:
                    del self.soft[key]
                    self.alive_sets[service].discard(key[1])

    def _reconcile_loop(self) -> None:
        while not self.bus.stop.wait(self.reconcile_s):
            for service in self.services:
                self.reconcile(service)


STALL_S = 1.0


class StallClock:
    """How long this process itself was not running (SIGSTOP, a starved machine, a worker
    stuck in one long step), so its deadlines can count only the time it was awake: a peer
    must not be blamed for a delay that was ours. `tick()` returns the seconds beyond
    `threshold` since the previous tick (0.0 normally)."""

    def __init__(self, threshold: float = STALL_S):
        self.threshold = threshold
        self.last = time.monotonic()

    def tick(self) -> float:
        now = time.monotonic()
        gap, self.last = now - self.last, now
        return gap if gap > self.threshold else 0.0
