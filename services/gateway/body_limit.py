"""The request-size limit, as ASGI middleware so an oversized body is refused before it is
read into memory (FastAPI would parse it first)."""
from __future__ import annotations

from fastapi.responses import JSONResponse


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
                invalid = JSONResponse({"detail": "invalid Content-Length"}, 400)
                return await invalid(scope, receive, send)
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
