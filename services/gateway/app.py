"""The FastAPI application: the factory that puts the routers, dependencies and error model
together (routes in services/gateway/routers/, dependencies in deps.py).

Writes (POST) need `Authorization: Bearer $L2S_API_TOKEN` when that variable is set. Bodies
over the size limit get 413 before they are read; validation errors and requests over a
quota get 422 naming the field (and the limit), a full queue 429; unknown ids 404; /docs
is served offline (docs.py). Every accepted run is in SQLite before the 202 reply.
"""
from __future__ import annotations

from fastapi import Depends, FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from services.gateway import docs
from services.gateway.body_limit import BodyLimit
from services.gateway.deps import single_query_values
from services.gateway.metrics import Metrics
from services.gateway.routers import health, runs, scenarios, suites, ui
from services.gateway.settings import Settings
from services.gateway.storage import Storage


def create_app(settings: Settings, storage: Storage, metrics: Metrics, alive=None,
               live=None, bus_status=None) -> FastAPI:
    """`alive(service) -> [replica ids]` comes from the Zenoh bus (None: no bus attached);
    `live` is the viewer's LiveHub on that bus (None: the viewer replays stored runs only);
    `bus_status() -> None | reason` says whether the bus itself is reachable."""
    app = FastAPI(title="l2s gateway", version="1", docs_url=None, redoc_url=None,
                  description="Submit scenarios and suites, query runs and metrics.",
                  dependencies=[Depends(single_query_values)])
    docs.install(app, settings.max_candidates, settings.max_suite_n)   # /docs, offline
    app.state.settings, app.state.storage, app.state.metrics = settings, storage, metrics
    app.state.alive, app.state.live, app.state.scenes = alive, live, ui.SceneCache()
    app.state.bus_status = bus_status
    app.add_exception_handler(RequestValidationError, on_invalid)
    for module in (scenarios, suites, runs, health, ui):   # the order of the OpenAPI paths
        app.include_router(module.router)
    app.mount("/ui/static", StaticFiles(directory=ui.STATIC), name="ui-static")
    if settings.max_body_bytes:
        app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    return app


async def on_invalid(_request, exc: RequestValidationError) -> JSONResponse:
    """422 with each error's location, message and type (no echo of the input)."""
    detail = [{"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")}
              for e in exc.errors()]
    return JSONResponse({"detail": detail}, status_code=422)
