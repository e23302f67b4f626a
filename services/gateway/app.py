"""The FastAPI application: routers, dependencies, error model.

Writes (POST) need `Authorization: Bearer $L2S_API_TOKEN` when that variable is set. Bodies
over the size limit get 413 before they are read; validation errors get 422 naming the
field; unknown ids 404. Every accepted run is in SQLite before the 202 reply.
"""
from __future__ import annotations

import hmac
import json
import uuid

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response

from l2s.net import messages
from services.gateway import schemas as S
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage
from l2s.sim.commonroad_io import load_commonroad_bytes
from l2s.sim.evaluate import aggregate, error_summary
from l2s.sim.generator import scenario_name
from l2s.sim.scenario import ScenarioError

SERVICES = ("simulator", "planner", "world_model", "gateway")
ERRORS = {401: {"model": S.Error, "description": "missing or wrong bearer token"},
          413: {"model": S.Error, "description": "request body too large"},
          422: {"model": S.Error, "description": "invalid request (the field is named)"}}
NOT_FOUND = {404: {"model": S.Error, "description": "no such id"}}


class BodyLimit:
    """ASGI middleware: 413 for bodies over the limit, by header or while streaming."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        too_big = JSONResponse({"detail": f"request body exceeds {self.limit} bytes"}, 413)
        if length is not None:
            try:
                if int(length) > self.limit:
                    return await too_big(scope, receive, send)
            except ValueError:
                return await JSONResponse({"detail": "invalid Content-Length"}, 400)(scope, receive, send)
        if length is not None:
            return await self.app(scope, receive, send)
        # no Content-Length (chunked): read it here, up to the limit, then replay it
        chunks, seen, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                return await self.app(scope, _replay([msg], receive), send)
            chunks.append(msg.get("body", b""))
            seen += len(chunks[-1])
            more = msg.get("more_body", False)
            if seen > self.limit:
                return await too_big(scope, receive, send)
        body = b"".join(chunks)
        await self.app(scope, _replay([{"type": "http.request", "body": body, "more_body": False}],
                                      receive), send)


def _replay(messages, receive):
    """A receive() that hands out the buffered messages, then defers to the real one."""
    queue = list(messages)

    async def replayed():
        if queue:
            return queue.pop(0)
        return await receive()
    return replayed


def create_app(settings: Settings, storage: Storage, metrics: Metrics, alive=None) -> FastAPI:
    """`alive(service) -> [replica ids]` comes from the Zenoh bus (None: no bus attached)."""
    app = FastAPI(title="l2s gateway", version="1",
                  description="Submit scenarios and suites, query runs and metrics.")

    @app.exception_handler(RequestValidationError)
    async def on_invalid(_request, exc: RequestValidationError):
        detail = [{"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")}
                  for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    def require_token(request: Request) -> None:
        if not settings.api_token:
            return
        auth = request.headers.get("authorization", "")
        scheme, _, token = auth.partition(" ")
        if scheme.lower() != "bearer" or not hmac.compare_digest(token.encode(),
                                                                 settings.api_token.encode()):
            raise HTTPException(401, "missing or wrong bearer token (Authorization: Bearer ...)",
                                headers={"WWW-Authenticate": "Bearer"})

    writes = APIRouter(dependencies=[Depends(require_token)], responses=ERRORS)
    reads = APIRouter()

    @writes.post("/scenarios", status_code=202, response_model=S.Accepted,
                 summary="Submit one run")
    def post_scenario(req: S.RunRequest) -> S.Accepted:
        if isinstance(req.scenario, S.CommonRoadScenario):
            label = req.scenario.name or messages.UPLOAD_NAME
            xml = req.scenario.commonroad_xml.encode()
            try:
                sc = load_commonroad_bytes(xml, label)
            except ScenarioError as exc:
                raise HTTPException(422, f"scenario.commonroad_xml: {exc}") from None
            except Exception as exc:   # never a 500 for a document we cannot use
                raise HTTPException(422, f"scenario.commonroad_xml: {label}: cannot use it "
                                         f"({type(exc).__name__})") from None
            name = sc.name
            scenario = messages.commonroad_scenario(xml=xml, name=label)
        else:
            name = scenario_name(req.scenario.suite, req.scenario.seed, req.scenario.index)
            scenario = messages.generated_scenario(suite=req.scenario.suite, seed=req.scenario.seed,
                                                   index=req.scenario.index)
        run_id = uuid.uuid4().hex
        storage.add_runs([{"id": run_id, "setting": req.setting, "scenario": scenario,
                           "replan_steps": req.replan_steps, "scenario_name": name}])
        metrics.accepted.inc()
        return S.Accepted(run_id=run_id, status="queued")

    @writes.post("/suites", status_code=202, response_model=S.SuiteAccepted,
                 summary="Submit a suite: every setting on n scenarios")
    def post_suite(req: S.SuiteRequest) -> S.SuiteAccepted:
        suite_id = uuid.uuid4().hex
        runs = [{"id": uuid.uuid4().hex, "suite_id": suite_id, "setting": s,
                 "scenario": messages.generated_scenario(suite=req.suite, seed=req.seed, index=i),
                 "scenario_name": scenario_name(req.suite, req.seed, i)}
                for s in req.settings for i in range(req.n)]
        storage.add_runs(runs, {"id": suite_id, "settings": req.settings, "suite": req.suite,
                                "n": req.n, "seed": req.seed})
        metrics.accepted.inc(len(runs))
        return S.SuiteAccepted(suite_id=suite_id, runs=len(runs), status="queued")

    @reads.get("/suites/{suite_id}", response_model=S.SuiteStatus, responses=NOT_FOUND,
               summary="Suite progress and a paper-style table per setting")
    def get_suite(suite_id: str) -> S.SuiteStatus:
        suite = storage.suite(suite_id)
        if suite is None:
            raise HTTPException(404, f"no suite {suite_id!r}")
        rows = storage.suite_runs(suite_id)
        progress: dict[str, int] = {}
        for r in rows:
            progress[r["status"]] = progress.get(r["status"], 0) + 1
        settings_list = json.loads(suite["settings"])
        table = []
        for s in settings_list:
            # every ended run counts; one that never drove (rejected, lost) as an error episode
            details = []
            for r in rows:
                if r["setting"] != s or r["status"] not in ("finished", "failed"):
                    continue
                if r["summary"]:
                    d = json.loads(r["summary"])
                    d["outcome"] = r["outcome"]
                else:
                    d = error_summary(r["scenario_name"] or r["id"], s, r["reason"] or "failed")
                details.append(d)
            if not details:
                continue
            agg = aggregate(s, details)
            table.append(S.SettingRow(**{k: agg[k] for k in S.SettingRow.model_fields}))
        done = sum(progress.get(k, 0) for k in ("finished", "failed")) == len(rows)
        return S.SuiteStatus(suite_id=suite_id, suite=suite["suite"], n=suite["n"],
                             seed=suite["seed"], settings=settings_list, total=len(rows),
                             progress=progress, done=done, table=table)

    @reads.get("/runs", response_model=list[S.RunBrief], summary="List runs")
    def list_runs(status: str | None = Query(None, pattern="^(queued|running|finished|failed)$"),
                  suite_id: str | None = Query(None, max_length=64),
                  limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0, le=10 ** 9)):
        return storage.runs(status, suite_id, limit, offset)

    @reads.get("/runs/{run_id}", response_model=S.RunDetail, responses=NOT_FOUND,
               summary="One run: status, outcome, trajectory")
    def get_run(run_id: str):
        row = storage.run(run_id)
        if row is None:
            raise HTTPException(404, f"no run {run_id!r}")
        out = {k: row[k] for k in S.RunBrief.model_fields}
        out.update(scenario=_scenario_view(row["scenario"]), summary=json.loads(row["summary"]) if row["summary"] else None,
                   trajectory=_arrays(json.loads(row["trajectory"])) if row["trajectory"] else None,
                   deliveries=storage.deliveries(run_id))
        return out

    @reads.get("/runs/{run_id}/cycles", response_model=list[dict], responses=NOT_FOUND,
               summary="Per-cycle planner statistics of a run")
    def get_cycles(run_id: str):
        if storage.run(run_id) is None:
            raise HTTPException(404, f"no run {run_id!r}")
        return storage.cycles(run_id)

    @reads.get("/healthz", response_model=S.Health, summary="Which services are alive")
    def healthz() -> S.Health:
        services = {s: (alive(s) if alive else []) for s in SERVICES}
        try:
            storage.counts()
            db = "ok"
        except Exception as exc:
            db = f"error: {exc}"
        ok = all(services[s] for s in SERVICES) and db == "ok"
        return S.Health(status="ok" if ok else "degraded", services=services, database=db)

    @reads.get("/metrics", summary="Prometheus metrics (text format)",
               responses={200: {"content": {"text/plain": {}}}})
    def get_metrics() -> Response:
        metrics.queue_depth.set(storage.counts().get("queued", 0))
        return Response(metrics.render(), media_type="text/plain; version=0.0.4; charset=utf-8")

    app.include_router(writes)
    app.include_router(reads)
    if settings.max_body_bytes:
        app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    return app


def _scenario_view(spec: dict) -> dict:
    """The stored wire form, with the size of an uploaded document instead of the document."""
    if spec["kind"] == "commonroad":
        return {"kind": "commonroad", "name": spec["name"], "xml_bytes": len(spec["xml"])}
    return spec


def _arrays(traj: dict) -> dict:
    """Stored trajectories keep the wire's typed-array form; the API returns plain lists."""
    out = {}
    for k, v in traj.items():
        out[k] = v.get("data") if isinstance(v, dict) and "data" in v else v
    return out
