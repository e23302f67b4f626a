"""What the routers share, as FastAPI dependencies: the settings, the store, the metrics and
the liveliness lookup (create_app puts them on app.state, so one process can hold several
apps, as the tests do), the bearer-token check of every write, and the documented errors."""
from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from services.gateway import schemas as S
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage

ERRORS = {401: {"model": S.Error, "description": "missing or wrong bearer token"},
          413: {"model": S.Error, "description": "request body too large"},
          422: {"model": S.Error, "description": "invalid request (the field is named)"}}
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


# the keyword arguments of every write route: the token check and the errors it may answer
WRITE = {"dependencies": [Depends(require_token)], "responses": ERRORS}
