"""Operations: which services are alive (GET /healthz) and Prometheus metrics (GET /metrics)."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from services.gateway import schemas as S
from services.gateway.deps import AliveDep, MetricsDep, StorageDep

SERVICES = ("simulator", "planner", "world_model", "gateway")

router = APIRouter()


@router.get("/healthz", response_model=S.Health, summary="Which services are alive")
def healthz(storage: StorageDep, alive: AliveDep) -> S.Health:
    services = {s: (alive(s) if alive else []) for s in SERVICES}
    try:
        storage.counts()
        db = "ok"
    except Exception as exc:
        db = f"error: {exc}"
    ok = all(services[s] for s in SERVICES) and db == "ok"
    return S.Health(status="ok" if ok else "degraded", services=services, database=db)


@router.get("/metrics", summary="Prometheus metrics (text format)",
            responses={200: {"content": {"text/plain": {}}}})
def get_metrics(storage: StorageDep, metrics: MetricsDep) -> Response:
    metrics.queue_depth.set(storage.counts().get("queued", 0))
    return Response(metrics.render(), media_type="text/plain; version=0.0.4; charset=utf-8")
