"""Background work of the gateway: hand queued runs to simulators, collect results.

Dispatch: every queued run goes to the live simulator replica with the fewest running runs,
by a `start` query addressed to that replica alone (so exactly one simulator serves it); a
busy replica is skipped, a rejection marks the run failed with the simulator's reason. A run
whose simulator disappears for STALE_S seconds is queued again (the simulator deduplicates
by run id if it was only slow). Collection: simulators' result outboxes are pulled and
acknowledged only after the result is stored, so nothing is lost across gateway restarts.
A result is stored only from the simulator the run was dispatched to, in an outbox answered
under that simulator's own key (which the secure bus's access control binds to its user).
"""
from __future__ import annotations

import threading
import time

from l2s.net import messages, wire
from l2s.net.bus import Bus, sim_keys
from l2s.net.peers import PeerView
from services.gateway.metrics import Metrics
from services.gateway.storage import Storage

STALE_S = 5.0
TICK_S = 0.2
MAX_ATTEMPTS = 3


class Dispatcher:
    def __init__(self, bus: Bus, storage: Storage, metrics: Metrics, capacity: int = 8,
                 peers: PeerView | None = None):
        self.bus, self.storage, self.metrics, self.capacity = bus, storage, metrics, capacity
        self.peers = peers or PeerView(bus, ("simulator",), reconcile_s=0)
        self.missing_since: dict[str, float] = {}
        self.held: dict[str, set[str]] = {}        # simulator -> run ids it reported holding
        self.sticky: dict[str, str] = {}           # run -> simulator that got an unanswered start
        self.thread = threading.Thread(target=self.loop, name="dispatcher", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def loop(self) -> None:
        while not self.bus.stop.is_set():
            try:
                self.collect()
                self.requeue_stale()
                self.dispatch()
                self.metrics.queue_depth.set(self.storage.counts().get("queued", 0))
            except Exception as exc:  # keep the loop alive whatever a peer sends
                self.bus.log("dispatch_error", level="error", error=f"{type(exc).__name__}: {exc}")
            self.bus.stop.wait(TICK_S)

    def dispatch(self) -> None:
        sims = self.peers.alive("simulator")
        if not sims:
            return
        load = {s: 0 for s in sims}
        for r in self.storage.running():
            if r["simulator"] in load:
                load[r["simulator"]] += 1
        for run in self.storage.queued(limit=4 * self.capacity * len(sims)):
            free = [s for s in sims if load[s] < self.capacity]
            if not free:
                return
            sim = min(free, key=lambda s: (load[s], s))
            # a start that went unanswered may still have been accepted: ask the same replica
            # again (it deduplicates by run id) as long as it is alive
            prior = self.sticky.get(run["id"])
            if prior in sims:
                if load[prior] >= self.capacity:
                    continue
                sim = prior
            start = messages.start(run_id=run["id"], setting=run["setting"],
                                   scenario=run["scenario"], replan_steps=run["replan_steps"],
                                   keep_candidates=bool(run.get("keep_candidates")))
            self.sticky[run["id"]] = sim
            replies = self.bus.query(sim_keys(sim)["start"], start, timeout=5.0)
            if not replies:
                load[sim] = self.capacity          # unresponsive: try it again next tick
                continue
            reply = messages.read_start_reply(wire.decode(replies[0], "start_reply"))
            if reply["accepted"]:
                self.storage.mark_running(run["id"], sim)
                self.sticky.pop(run["id"], None)
                load[sim] += 1
            elif reply.get("busy"):                 # not taken: any replica may have it next
                load[sim] = self.capacity
                self.sticky.pop(run["id"], None)
            else:
                self.sticky.pop(run["id"], None)
                self.storage.mark_failed(run["id"], f"rejected by simulator: {reply.get('error')}")
                self.metrics.runs.labels(outcome="rejected").inc()

    def collect(self) -> None:
        owners = None
        for key, payload in self.bus.query(sim_keys("*")["results"], timeout=2.0, keyed=True):
            try:
                msg = messages.read_results(wire.decode(payload, "results"))
            except wire.WireError as exc:
                self.bus.log("dropped_results", level="warning", reason=str(exc))
                continue
            sim = str(msg.get("simulator"))
            if key != sim_keys(sim)["results"]:     # on a secure bus only sim may answer there
                self.bus.log("results_refused", level="warning", key=key, simulator=sim,
                             reason="the outbox names another simulator than its key")
                continue
            self.held[sim] = {str(i) for i in msg.get("held", [])}
            if owners is None:
                owners = {r["id"]: r["simulator"] for r in self.storage.running()}
            stored = []
            for body in msg.get("results", []):
                run_id = str(body.get("run_id"))
                if str(body.get("simulator")) != sim or sim not in (owners.get(run_id),
                                                                    self.sticky.get(run_id)):
                    # only the simulator the run was dispatched to may end it; acked, so a
                    # stale or forged result does not come back every poll
                    self.bus.log("result_refused", level="warning", run_id=run_id,
                                 simulator=sim, dispatched_to=owners.get(run_id))
                    stored.append(run_id)
                    continue
                try:
                    if self.storage.store_result(body):
                        self.metrics.observe_result(body)
                except Exception as exc:   # one bad result must not block the rest: log, ack
                    self.bus.log("result_unstorable", level="error", run_id=body.get("run_id"),
                                 error=f"{type(exc).__name__}: {exc}")
                stored.append(run_id)
            if stored:
                self.bus.query(sim_keys(sim)["ack"],
                               messages.ack(run_ids=stored), timeout=2.0)

    def requeue_stale(self) -> None:
        now = time.time()
        alive = set(self.peers.alive("simulator"))
        stale = []
        running = self.storage.running()
        for gone in set(self.missing_since) - {r["id"] for r in running}:
            del self.missing_since[gone]          # finished or failed meanwhile
        for r in running:
            held = self.held.get(r["simulator"])
            # alive and holding the run (or not heard from yet): fine
            if r["simulator"] in alive and (held is None or r["id"] in held):
                self.missing_since.pop(r["id"], None)
                continue
            first = self.missing_since.setdefault(r["id"], now)
            if now - first > STALE_S:
                stale.append(r["id"])
                self.missing_since.pop(r["id"], None)
        if stale:
            self.bus.log("requeued", runs=stale)
            self.storage.requeue(stale, MAX_ATTEMPTS)
