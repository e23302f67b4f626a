"""The liveliness view (l2s/net/peers.py) and the busy processes of the --busy benches, without
a network: events make the view, a get only adds, and what it adds lapses unless seen again."""
import os
import threading
import time

from l2s.net import peers as P
from l2s.net.peers import PeerView, StallClock
from l2s.tools.busy import Busy


class FakeBus:
    def __init__(self):
        self.watchers, self.found, self.stop = {}, {}, threading.Event()

    def watch_alive(self, service, callback):
        self.watchers[service] = callback

    def alive(self, service, timeout=1.0):
        return list(self.found.get(service, []))


def test_events_make_the_view_and_a_get_only_adds():
    bus = FakeBus()
    view = PeerView(bus, ("planner",), reconcile_s=0)
    bus.watchers["planner"]("p0", True)
    bus.watchers["planner"]("p1", True)
    bus.watchers["planner"]("p0", False)
    assert view.alive("planner") == ["p1"]
    bus.found["planner"] = []                   # a get that misses a live replica removes nothing
    view.reconcile("planner")
    assert view.alive("planner") == ["p1"]
    bus.found["planner"] = ["p2"]               # one the events missed is added
    view.reconcile("planner")
    assert view.alive("planner") == ["p1", "p2"]


def test_a_replica_withdrawn_after_a_get_started_is_not_revived_and_additions_lapse(monkeypatch):
    bus = FakeBus()
    view = PeerView(bus, ("planner",), reconcile_s=0)
    bus.watchers["planner"]("p0", True)

    def late_get(service, timeout=1.0):         # p0 withdraws while the get is under way
        bus.watchers["planner"]("p0", False)
        return ["p0"]

    bus.alive = late_get
    view.reconcile("planner")
    assert view.alive("planner") == []
    bus.alive = lambda service, timeout=1.0: ["p9"]
    view.reconcile("planner")
    assert view.alive("planner") == ["p9"]
    monkeypatch.setattr(P, "SOFT_TTL_S", -1.0)  # not seen again in time: it lapses
    bus.alive = lambda service, timeout=1.0: []
    view.reconcile("planner")
    assert view.alive("planner") == []


def test_wait_for_returns_when_a_replica_appears_and_gives_up_at_its_deadline():
    bus = FakeBus()
    view = PeerView(bus, ("world_model",), reconcile_s=0)
    threading.Timer(0.2, lambda: bus.watchers["world_model"]("wm0", True)).start()
    t0 = time.monotonic()
    assert view.wait_for("world_model", 5.0) == ["wm0"]
    assert time.monotonic() - t0 < 4.0
    assert view.wait_for("world_model", 0.1, accept=lambda ids: "wm1" in ids) == ["wm0"]


def test_the_stall_clock_reports_only_gaps_beyond_its_threshold():
    clock = StallClock(threshold=1.0)
    assert clock.tick() == 0.0
    clock.last -= 12.0
    assert clock.tick() >= 12.0
    assert clock.tick() == 0.0


def test_busy_processes_spin_only_when_resumed_and_are_gone_after_the_block():
    def state(pid):
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]

    def states(pids, want):
        deadline = time.time() + 10
        while {state(p) for p in pids} != {want} and time.time() < deadline:
            time.sleep(0.02)
        return {state(p) for p in pids}

    with Busy(2, max_s=60) as spinners:
        pids = [p.pid for p in spinners.procs]
        assert states(pids, "T") == {"T"}                 # stopped until resumed
        spinners.resume()
        assert states(pids, "R") == {"R"}
        spinners.pause()
        assert states(pids, "T") == {"T"}
        assert all(os.getsid(p) == p for p in pids)       # each in a session of its own
    assert all(not os.path.exists(f"/proc/{p}") for p in pids)


def test_alive_since_holds_only_for_a_replica_not_withdrawn_since():
    bus = FakeBus()
    view = PeerView(bus, ("planner",), reconcile_s=0)
    bus.watchers["planner"]("p0", True)
    since = time.monotonic()
    assert view.alive_since("planner", since, "p0") and view.alive_since("planner", since)
    assert not view.alive_since("planner", since, "p1")
    bus.watchers["planner"]("p0", False)          # restarted under the same id: not the same
    bus.watchers["planner"]("p0", True)
    assert view.alive("planner") == ["p0"] and not view.alive_since("planner", since, "p0")
    assert view.alive_since("planner", time.monotonic(), "p0")
