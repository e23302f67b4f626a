"""The web viewer (/ui): pages, the JSON they draw from, and Server-Sent Events for live runs.

Everything here is a read, open like the API's other GETs. Pages are static files shipped in
the package (services/gateway/static/: HTML, one script, one style sheet; no CDN, no build);
an unknown id gets a 404 page that says so. The scene of a run (lanelets, Gamma, goal,
obstacle tracks) is rebuilt from its stored scenario by the library (l2s.sim.view) and cached.
Live runs stream `plan` and `candidates` events from the bus (services/gateway/live.py);
suites stream their table whenever it changes.
"""
from __future__ import annotations

import asyncio
import html
import json
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, StreamingResponse

from l2s.net import wire
from l2s.sim.commonroad_io import load_commonroad_bytes
from l2s.sim.generator import generate_scenario
from l2s.sim.view import scene_view
from services.gateway.deps import StorageDep
from services.gateway.live import candidates_event
from services.gateway.routers.suites import get_suite

STATIC = Path(__file__).resolve().parents[1] / "static"
ENDED = ("finished", "failed")
SSE_TICK_S = 0.5
SSE_MAX_S = 600.0           # a stream ends after this; EventSource reconnects by itself
SCENE_CACHE = 32

router = APIRouter(include_in_schema=False)


class SceneCache:
    """The last SCENE_CACHE scenes drawn (rebuilding a CommonRoad upload takes ~2 s)."""

    def __init__(self):
        self.items: OrderedDict[str, dict] = OrderedDict()
        self.lock = threading.Lock()

    def get(self, key: str) -> dict | None:
        with self.lock:
            return self.items.get(key)

    def put(self, key: str, view: dict) -> None:
        with self.lock:
            self.items[key] = view
            while len(self.items) > SCENE_CACHE:
                self.items.popitem(last=False)


def page(name: str) -> FileResponse:
    return FileResponse(STATIC / name, media_type="text/html; charset=utf-8",
                        headers={"Cache-Control": "no-cache"})


def not_found(kind: str, ident: str) -> HTMLResponse:
    """A page that says what was not found and where to go, instead of an empty viewer."""
    ident = html.escape(ident[:80])
    body = (f"<!doctype html><html lang=en><head><meta charset=utf-8><title>l2s: no such "
            f"{kind}</title><link rel=stylesheet href=/ui/static/viewer.css></head><body>"
            f"<header><a href=/ui>l2s viewer</a></header><main class=notfound>"
            f"<h1>No {kind} <code>{ident}</code></h1><p id=notfound>This gateway has no {kind} "
            f"with that id. It may belong to another gateway's database, or the id is "
            f"mistyped.</p><p><a href=/ui>All suites</a> &middot; <a href=/ui/runs>all runs"
            f"</a></p></main></body></html>")
    return HTMLResponse(body, status_code=404)


# ------------------------------------------------------------------------------ pages
@router.get("/ui")
def ui_home():
    return page("index.html")


@router.get("/ui/runs")
def ui_runs():
    return page("runs.html")


@router.get("/ui/suites/{suite_id}")
def ui_suite(suite_id: str, storage: StorageDep):
    if storage.suite(suite_id) is None:
        return not_found("suite", suite_id)
    return page("suite.html")


@router.get("/ui/runs/{run_id}")
def ui_run(run_id: str, storage: StorageDep):
    if storage.run(run_id) is None:
        return not_found("run", run_id)
    return page("run.html")


# ------------------------------------------------------------------------------- data
@router.get("/ui/api/suites")
def api_suites(storage: StorageDep):
    return storage.suites()


def _run_or_404(storage, run_id: str) -> dict:
    row = storage.run(run_id)
    if row is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return row


def build_scene(row: dict) -> dict:
    """The run's scenario rebuilt from its stored spec, drawn by l2s.sim.view."""
    spec = row["scenario"]
    if spec["kind"] == "generated":
        sc = generate_scenario(spec["suite"], spec["seed"], spec["index"])
    else:
        sc = load_commonroad_bytes(spec["xml"], spec["name"])
    return scene_view(sc)


@router.get("/ui/api/runs/{run_id}/scene")
def api_scene(run_id: str, request: Request, storage: StorageDep):
    row = _run_or_404(storage, run_id)
    cache = request.app.state.scenes
    view = cache.get(run_id)
    if view is None:
        try:
            view = build_scene(row)
        except Exception as exc:     # an upload this gateway accepted but cannot redraw
            raise HTTPException(422, f"scenario of run {run_id}: cannot draw it "
                                     f"({type(exc).__name__}: {exc})") from None
        cache.put(run_id, view)
    return {"run": run_meta(row), "scene": view}


def run_meta(row: dict) -> dict:
    return {"id": row["id"], "suite_id": row["suite_id"], "setting": row["setting"],
            "status": row["status"], "outcome": row["outcome"], "reason": row["reason"],
            "scenario_name": row["scenario_name"], "replan_steps": row["replan_steps"],
            "keep_candidates": bool(row["keep_candidates"])}


def _list(v):
    return v.get("data") if isinstance(v, dict) and "data" in v else v


@router.get("/ui/api/runs/{run_id}/replay")
def api_replay(run_id: str, storage: StorageDep):
    """A run as stored: the executed trajectory (every simulation step), each cycle's
    counts and which cycles have a stored candidate set."""
    row = _run_or_404(storage, run_id)
    traj = json.loads(row["trajectory"]) if row["trajectory"] else {}
    trajectory = {k: np.round(np.asarray(_list(traj[k]), float), 3).tolist()
                  for k in ("t", "x", "y", "psi", "v") if k in traj}
    cycles = [{"cycle": i, "counts": c.get("counts"), "fallback": c.get("fallback"),
               "chosen_class": c.get("chosen_class"),
               "runtime_ms": (c.get("runtime_ms") or {}).get("total"),
               "loop_ms": c.get("loop_ms")} for i, c in enumerate(storage.cycles(run_id))]
    return {"run": run_meta(row), "trajectory": trajectory, "cycles": cycles,
            "candidate_cycles": storage.candidate_cycles(run_id),
            "candidate_bytes": storage.candidate_bytes(run_id)}


@router.get("/ui/api/runs/{run_id}/candidates/{cycle}")
def api_candidates(run_id: str, cycle: int, storage: StorageDep):
    _run_or_404(storage, run_id)
    raw = storage.candidates(run_id, cycle)
    if raw is None:
        raise HTTPException(404, f"run {run_id!r} has no stored candidate set for cycle {cycle}")
    return candidates_event(wire.decode(raw, "candidates"))


# -------------------------------------------------------------------------------- SSE
def sse(event: str, data) -> bytes:
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n".encode()


@router.get("/ui/api/runs/{run_id}/events")
async def api_run_events(run_id: str, request: Request, storage: StorageDep):
    """`status` now and on every change, `plan` and `candidates` as the run drives (needs
    the bus), `end` once its result is stored."""
    _run_or_404(storage, run_id)
    hub = request.app.state.live

    async def stream():
        q = hub.watch(run_id) if hub is not None else None
        started, last, checked = time.time(), None, 0.0
        try:
            while time.time() - started < SSE_MAX_S and not await request.is_disconnected():
                if time.time() - checked >= SSE_TICK_S:      # the store, twice a second
                    checked = time.time()
                    row = await asyncio.to_thread(storage.run, run_id)
                    if row["status"] != last:
                        last = row["status"]
                        yield sse("status", run_meta(row))
                    if last in ENDED:
                        yield sse("end", run_meta(row))
                        return
                if q is None:
                    await asyncio.sleep(SSE_TICK_S)
                    continue
                try:
                    ev = await asyncio.wait_for(q.get(), SSE_TICK_S)
                except asyncio.TimeoutError:
                    yield b": tick\n\n"
                    continue
                yield sse(ev["kind"], ev)
                while not q.empty():            # drain what queued meanwhile
                    ev = q.get_nowait()
                    yield sse(ev["kind"], ev)
        finally:
            if q is not None:
                hub.unwatch(run_id, q)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.get("/ui/api/suites/{suite_id}/events")
async def api_suite_events(suite_id: str, request: Request, storage: StorageDep):
    """`suite` (GET /suites/{id}'s body) now and whenever it changes; `end` when done."""
    if storage.suite(suite_id) is None:
        raise HTTPException(404, f"no suite {suite_id!r}")

    async def stream():
        started, last = time.time(), None
        while time.time() - started < SSE_MAX_S and not await request.is_disconnected():
            status = (await asyncio.to_thread(get_suite, suite_id, storage)).model_dump()
            if status != last:
                last = status
                yield sse("suite", status)
            if status["done"]:
                yield sse("end", {"suite_id": suite_id})
                return
            await asyncio.sleep(SSE_TICK_S)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
