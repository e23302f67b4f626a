"""Which simulator a run belongs to, as one service replica sees it: the first one wins.

On a secure bus the sender chunk of a per-run key is bound to the publishing user
(l2s/net/acl.py), so the first simulator that sends a run's scene or observation is taken as
that run's simulator, and another simulator user can then neither feed nor end the run here.
The planner and the world model keep one such table each; it is bounded (oldest runs are
forgotten first, a run that is used again moves to the back) and each refused (run, sender)
pair is logged once, at most `LOGGED_MAX` of them, so a flood of forged messages costs neither
memory nor log volume.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

LOGGED_MAX = 64


class RunOwners:
    def __init__(self, bus, bound: int, event: str):
        self.bus, self.bound, self.event = bus, bound, event
        self._owners: OrderedDict[str, str] = OrderedDict()
        self._lock = threading.Lock()
        self._logged: set = set()

    def claim(self, run_id: str, sender: str) -> str:
        """The run's simulator; `sender` becomes it when the run has none yet."""
        with self._lock:
            owner = self._owners.setdefault(run_id, sender)
            self._owners.move_to_end(run_id)
            while len(self._owners) > self.bound:
                self._owners.popitem(last=False)
        return owner

    def owner(self, run_id: str) -> str | None:
        with self._lock:
            return self._owners.get(run_id)

    def release(self, run_id: str) -> None:
        """The run ended: its entry goes (a later run cannot reuse an id: ids are uuid4)."""
        with self._lock:
            self._owners.pop(run_id, None)

    def __contains__(self, run_id: str) -> bool:
        with self._lock:
            return run_id in self._owners

    def __len__(self) -> int:
        with self._lock:
            return len(self._owners)

    def refuse(self, run_id: str, sender: str, reason: str) -> None:
        """Log a refused message, once per (run, sender) pair."""
        with self._lock:
            if (run_id, sender) in self._logged or len(self._logged) >= LOGGED_MAX:
                return
            self._logged.add((run_id, sender))
            owner = self._owners.get(run_id)
        self.bus.log(self.event, level="warning", run_id=run_id, sender=sender,
                     simulator=owner, reason=reason)
