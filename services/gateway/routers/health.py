"""Operations: which services are alive (GET /healthz) and Prometheus metrics (GET /metrics)."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from services.gateway import schemas as S
from services.gateway.deps import AliveDep, BusStatusDep, MetricsDep, StorageDep

SERVICES = ("simulator", "planner", "world_model", "gateway")

router = APIRouter()


@router.get("/healthz", response_model=S.Health, summary="Which services are alive")
def healthz(storage: StorageDep, alive: AliveDep, bus_status: BusStatusDep) -> S.Health:
    """Live replicas from the gateway's liveliness view (events, not a get per request: a
    get can miss live replicas); degraded when a service has none, the database fails or
    the bus (the router) is out of reach."""
    services = {s: (alive(s) if alive else []) for s in SERVICES}
    bus = "no bus attached" if alive is None else ((bus_status() if bus_status else None) or "ok")
    try:
        storage.counts()
        db = "ok"
    except Exception as exc:
        db = f"error: {exc}"
    ok = all(services[s] for s in SERVICES) and db == "ok" and bus == "ok"
    return S.Health(status="ok" if ok else "degraded", services=services, database=db, bus=bus)


@router.get("/metrics", summary="Prometheus metrics (text format)",
            responses={200: {"content": {"text/plain": {}}}})
def get_metrics(storage: StorageDep, metrics: MetricsDep) -> Response:
    metrics.queue_depth.set(storage.counts().get("queued", 0))
    return Response(metrics.render(), media_type="text/plain; version=0.0.4; charset=utf-8")
