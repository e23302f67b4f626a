"""The API's interactive page (/docs) served offline, and an OpenAPI document that says what
this server accepts.

Swagger UI's JavaScript and CSS come from the pinned `swagger-ui-bundle` package, mounted at
/docs/static, so /docs works on a machine without Internet access (FastAPI's default page
loads them from a public CDN). The document's setting names carry a pattern computed from
this server's quota (L2S_MAX_CANDIDATES) and the suite size its `maximum` (L2S_MAX_SUITE_N),
so a request valid by the document is one the server accepts.
"""
from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.staticfiles import StaticFiles

from l2s.core.setting import MAX_NEIGHBOURHOOD_LAYERS, MAX_UNIFORM_GOALS

DOCS_STATIC = "/docs/static"


def number_pattern(n: int) -> str:
    """A regex matching the decimal numbers 1..n (no leading zeros)."""
    digits = str(n)
    alts = []
    if len(digits) > 1:
        alts.append(f"[1-9][0-9]{{0,{len(digits) - 2}}}")
    for i, ch in enumerate(digits):
        lo = 1 if i == 0 else 0
        top = int(ch) - 1
        if top >= lo:
            rest = len(digits) - i - 1
            alts.append(digits[:i] + f"[{lo}-{top}]" + (f"[0-9]{{{rest}}}" if rest else ""))
    alts.append(digits)
    return "(?:" + "|".join(alts) + ")"


def setting_pattern(max_candidates: int) -> str:
    """The setting names parse_setting accepts whose candidates per cycle are within
    `max_candidates`: B1..B<n>, random, RL<k> and RLA<k> for (2k+1)^3 within it."""
    n = min(max_candidates, MAX_UNIFORM_GOALS)
    k = max(j for j in range(MAX_NEIGHBOURHOOD_LAYERS + 1) if j == 0 or (2 * j + 1) ** 3
            <= max_candidates)
    if (2 * k + 1) ** 3 > max_candidates:
        k = -1                                       # not even RL0 (1 candidate) fits: n < 1
    alts = [f"B{number_pattern(n)}", "random"]
    if k >= 0:
        alts.append(f"RL0*[0-{k}]?")
    if k >= 1:
        alts.append(f"RLA(?:0*[1-{k}])" + ("?" if k >= 3 else ""))   # RLA alone: 3 layers
    return "^(?:" + "|".join(alts) + ")$"


def install(app: FastAPI, max_candidates: int, max_suite_n: int) -> None:
    """Offline /docs and the quota-aware OpenAPI document on `app` (docs_url=None)."""
    import swagger_ui_bundle

    app.mount(DOCS_STATIC, StaticFiles(directory=swagger_ui_bundle.swagger_ui_path),
              name="docs-static")

    @app.get("/docs", include_in_schema=False)
    async def docs():
        return get_swagger_ui_html(
            openapi_url=app.openapi_url, title=f"{app.title} - API",
            swagger_js_url=f"{DOCS_STATIC}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_STATIC}/swagger-ui.css",
            swagger_favicon_url=f"{DOCS_STATIC}/favicon-32x32.png")

    pattern = setting_pattern(max_candidates)
    plain = app.openapi

    def openapi():
        if app.openapi_schema is None:
            doc = plain()
            schemas = doc["components"]["schemas"]
            schemas["RunRequest"]["properties"]["setting"]["pattern"] = pattern
            schemas["SuiteRequest"]["properties"]["settings"]["items"]["pattern"] = pattern
            schemas["SuiteRequest"]["properties"]["n"]["maximum"] = max_suite_n
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi
