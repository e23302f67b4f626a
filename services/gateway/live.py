"""The gateway's window on live runs, for the web viewer (routers/ui.py).

Two feeds off the Zenoh bus:
- every `candidates` message (published only for runs submitted with store_candidates) is
  stored as it came, so a finished run replays its candidate sets from SQLite;
- while a browser watches a run, that run's `plan` and `result` topics are subscribed (the
  subscription is declared for the first watcher and undeclared after the last), so an
  unwatched stack pays nothing for the viewer.
Zenoh calls back on its own threads; events reach each watcher's asyncio queue through its
event loop (call_soon_threadsafe). A watcher that falls behind loses events, never blocks
the bus.
"""
from __future__ import annotations

import asyncio
import threading

import numpy as np

from l2s.net import messages, wire
from l2s.net.bus import Bus, run_key_parts, run_keys
from services.gateway.storage import Storage

QUEUE_MAX = 2000
CHOSEN_STRIDE = 5           # the plan's executed trajectory: every 5th of its 31 poses


def plan_event(msg: dict) -> dict:
    """What the viewer draws of one plan: the ego where the cycle starts, the chosen
    trajectory (downsampled) and the cycle's counts."""
    traj = msg.get("trajectory") or {}
    stats = msg.get("stats") or {}
    out = {"kind": "plan", "cycle": int(msg["cycle"]), "ok": bool(msg.get("ok"))}
    if out["ok"] and all(k in traj for k in ("x", "y", "psi", "v")):
        out["ego"] = [round(float(traj[k][0]), 3) for k in ("x", "y", "psi", "v")]
        out["chosen"] = np.round(np.stack([traj["x"], traj["y"]], -1)[::CHOSEN_STRIDE],
                                 2).tolist()
        out.update(counts=stats.get("counts"), fallback=stats.get("fallback"),
                   chosen_class=stats.get("chosen_class"),
                   runtime_ms=(stats.get("runtime_ms") or {}).get("total"))
    else:
        out["error"] = msg.get("error")
    return out


def candidates_event(msg) -> dict:
    """A candidates message (decoded) as JSON for the browser: metres, one decimal."""
    xy = messages.candidate_metres(msg)
    return {"kind": "candidates", "cycle": int(msg["cycle"]), "setting": msg["setting"],
            "classes": np.asarray(msg["classes"]).astype(int).tolist(),
            "xy": np.round(xy, 1).tolist(),
            "chosen": np.round(messages.candidate_metres(msg, "chosen"), 1).tolist(),
            "proposal": msg.get("proposal"), "fallback": msg.get("fallback", "none")}


class LiveHub:
    def __init__(self, bus: Bus, storage: Storage):
        self.bus, self.storage = bus, storage
        self.lock = threading.Lock()
        self.watchers: dict[str, list[tuple[asyncio.AbstractEventLoop, asyncio.Queue]]] = {}
        self.subs: dict[str, list] = {}
        self.stored = 0
        self._always = [bus.session.declare_subscriber(run_keys()["candidates"], self._on_candidates)]

    # ------------------------------------------------------------- watchers
    def watch(self, run_id: str) -> asyncio.Queue:
        """A queue of this run's live events for the calling coroutine's loop."""
        q: asyncio.Queue = asyncio.Queue(maxsize=QUEUE_MAX)
        entry = (asyncio.get_running_loop(), q)
        with self.lock:
            first = run_id not in self.watchers
            self.watchers.setdefault(run_id, []).append(entry)
        if first:
            keys = run_keys(run_id)
            subs = [self.bus.session.declare_subscriber(keys["plan"], self._on_plan),
                    self.bus.session.declare_subscriber(keys["result"], self._on_result)]
            with self.lock:
                self.subs[run_id] = subs
        return q

    def unwatch(self, run_id: str, q: asyncio.Queue) -> None:
        with self.lock:
            entries = [e for e in self.watchers.get(run_id, []) if e[1] is not q]
            if entries:
                self.watchers[run_id] = entries
                return
            self.watchers.pop(run_id, None)
            subs = self.subs.pop(run_id, [])
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:
                pass

    def watched(self) -> int:
        with self.lock:
            return sum(len(v) for v in self.watchers.values())

    def _send(self, run_id: str, event: dict) -> None:
        with self.lock:
            entries = list(self.watchers.get(run_id, []))
        for loop, q in entries:
            try:
                loop.call_soon_threadsafe(_offer, q, event)
            except RuntimeError:          # that loop has closed (the client went away)
                pass

    # ------------------------------------------------------------ callbacks
    @staticmethod
    def _run_id(sample) -> str:
        return str(sample.key_expr).split("/")[2]        # l2s/run/<run>/<topic>/<sender>

    def _decode(self, sample, kind: str):
        try:
            return wire.decode(sample.payload.to_bytes(), kind)
        except wire.WireError as exc:
            self.bus.log("dropped_message", level="warning", key=str(sample.key_expr),
                         reason=str(exc))
            return None

    def _on_candidates(self, sample) -> None:
        try:
            raw = sample.payload.to_bytes()
            msg = messages.read_candidates(wire.decode(raw, "candidates"))
            run_id = str(msg["run_id"])
            if self.storage.store_candidates(run_id, int(msg["cycle"]), raw):
                self.stored += 1
            with self.lock:
                watched = run_id in self.watchers
            if watched:
                self._send(run_id, candidates_event(msg))
        except Exception as exc:      # a bad message must not kill the subscriber
            self.bus.log("candidates_dropped", level="warning", key=str(sample.key_expr),
                         error=f"{type(exc).__name__}: {exc}")

    def _on_plan(self, sample) -> None:
        msg = self._decode(sample, "plan")
        if msg is not None:
            try:
                self._send(self._run_id(sample), plan_event(messages.read_plan(msg)))
            except Exception as exc:
                self.bus.log("plan_event_dropped", level="warning", error=str(exc))

    def _on_result(self, sample) -> None:
        msg = self._decode(sample, "result")
        if msg is None:
            return
        try:      # only the run's own simulator ends its live feed (the key names the sender)
            run_id, _topic, sender = run_key_parts(str(sample.key_expr))
            run = self.storage.run(run_id)
        except Exception as exc:
            self.bus.log("result_event_dropped", level="warning", error=str(exc))
            return
        if run is None or run.get("simulator") != sender:
            self.bus.log("result_event_refused", level="warning", run_id=run_id, sender=sender)
            return
        self._send(run_id, {"kind": "result", "outcome": msg.get("outcome"),
                            "reason": msg.get("reason")})

    def close(self) -> None:
        with self.lock:
            subs = [s for v in self.subs.values() for s in v] + self._always
            self.subs.clear()
            self._always = []
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:
                pass


def _offer(q: asyncio.Queue, event: dict) -> None:
    try:
        q.put_nowait(event)
    except asyncio.QueueFull:
        pass
