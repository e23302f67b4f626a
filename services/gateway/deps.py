"""What the routers share, as FastAPI dependencies: the settings, the store, the metrics and
the liveliness lookup (create_app puts them on app.state, so one process can hold several
apps, as the tests do), the bearer-token check of every write, and the documented errors."""
from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from l2s.core.setting import parse_setting
from services.gateway import schemas as S
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage

ERRORS = {400: {"model": S.Error, "description": "the body is not JSON, or its "
                                                 "Content-Length header is not a number"},
          401: {"model": S.Error, "description": "missing or wrong bearer token"},
          413: {"model": S.Error, "description": "request body too large"},
          422: {"model": S.Error, "description": "invalid request, or over a quota "
                                                 "(L2S_MAX_CANDIDATES, L2S_MAX_SUITE_N): "
                                                 "the field and the limit are named"},
          429: {"model": S.Error, "description": "the queue is full (L2S_MAX_QUEUED_RUNS): "
                                                 "try again when runs have finished"}}
NOT_FOUND = {404: {"model": S.Error, "description": "no such id"}}


# async: FastAPI would run a plain function in its thread pool, one hop per dependency
async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_storage(request: Request) -> Storage:
    return request.app.state.storage


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


async def get_alive(request: Request) -> Callable[[str], list[str]] | None:
    """`alive(service) -> [replica ids]` from the Zenoh bus; None when no bus is attached."""
    return request.app.state.alive


async def get_bus_status(request: Request) -> Callable[[], str | None] | None:
    """`bus_status() -> None | reason`: why the bus is out of reach (None when it is not)."""
    return getattr(request.app.state, "bus_status", None)


SettingsDep = Annotated[Settings, Depends(get_settings)]
StorageDep = Annotated[Storage, Depends(get_storage)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
AliveDep = Annotated[Callable[[str], list[str]] | None, Depends(get_alive)]
BusStatusDep = Annotated[Callable[[], str | None] | None, Depends(get_bus_status)]


async def require_token(request: Request, settings: SettingsDep) -> None:
    """Writes need `Authorization: Bearer $L2S_API_TOKEN` when a token is set (read from the
    header by hand, so the OpenAPI document does not list it as a parameter)."""
    if not settings.api_token:
        return
    auth = request.headers.get("authorization", "")
    scheme, _, token = auth.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(token.encode(),
                                                             settings.api_token.encode()):
        raise HTTPException(401, "missing or wrong bearer token (Authorization: Bearer ...)",
                            headers={"WWW-Authenticate": "Bearer"})


def over_limit(loc: list, msg: str) -> HTTPException:
    """A 422 in the validation errors' shape for a request over a configured quota."""
    return HTTPException(422, [{"loc": loc, "msg": msg, "type": "limit"}])


def check_candidates(settings: Settings, setting: str, loc: list) -> None:
    n = parse_setting(setting).candidates
    if n > settings.max_candidates:
        raise over_limit(loc, f"setting {setting!r} plans {n} candidates a cycle; this gateway "
                              f"allows at most {settings.max_candidates} (L2S_MAX_CANDIDATES)")


def check_queue(settings: Settings, storage: Storage, adding: int) -> None:
    """429 when `adding` more runs would queue more than L2S_MAX_QUEUED_RUNS."""
    queued = storage.counts().get("queued", 0)
    if queued + adding > settings.max_queued_runs:
        raise HTTPException(429, f"{queued} runs are queued; {adding} more would exceed "
                                 f"{settings.max_queued_runs} (L2S_MAX_QUEUED_RUNS)",
                            headers={"Retry-After": "10"})


async def single_query_values(request: Request) -> None:
    """A query parameter given twice (`?offset=1&offset=2`) is a 422 naming it, not the
    last value silently (every parameter of this API is a single value)."""
    for name in set(request.query_params.keys()):
        if len(request.query_params.getlist(name)) > 1:
            raise HTTPException(422, [{"loc": ["query", name], "msg": f"{name} is given "
                                       "more than once; give it once", "type": "repeated"}])


# the keyword arguments of every write route: the token check and the errors it may answer
WRITE = {"dependencies": [Depends(require_token)], "responses": ERRORS}
