"""The OpenAPI document against the server (schemathesis, every check) and /docs offline."""
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from services.gateway.app import create_app
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage

CHROMIUM = "/usr/bin/chromium"
EXAMPLES_PER_OPERATION = 100


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """The gateway's app (no bus) served by uvicorn on a free loopback port."""
    tmp = tmp_path_factory.mktemp("docs")
    settings = Settings(db_path=str(tmp / "docs.db"), max_body_bytes=100_000)
    storage = Storage(settings.db_path)
    srv = uvicorn.Server(uvicorn.Config(create_app(settings, storage, Metrics()), host="127.0.0.1",
                                        port=_free_port(), log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{srv.config.port}"
    deadline = time.time() + 30
    while not srv.started:
        assert time.time() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield url
    finally:
        srv.should_exit = True
        thread.join(timeout=10)
        storage.close()


def test_docs_page_references_only_local_assets_and_they_load(tmp_path):
    s = Settings(db_path=str(tmp_path / "d.db"))
    storage = Storage(s.db_path)
    try:
        c = TestClient(create_app(s, storage, Metrics()))
        page = c.get("/docs")
        assert page.status_code == 200
        assert not re.search(r"(?:https?:)?//[A-Za-z0-9.-]+\.[a-z]{2,}", page.text), page.text
        assets = re.findall(r'(?:src|href)="([^"]+)"', page.text)
        assert {a.rsplit("/", 1)[-1] for a in assets} >= {"swagger-ui-bundle.js", "swagger-ui.css"}
        for asset in assets:
            r = c.get(asset)
            assert r.status_code == 200 and len(r.content) > 100, asset
        assert c.get("/redoc").status_code == 404          # the CDN-only page is gone
    finally:
        storage.close()


def test_docs_renders_in_a_browser_with_the_network_cut_off(server):
    """Chromium with every request off 127.0.0.1 refused: the page still draws the API."""
    assert Path(CHROMIUM).exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    from playwright.sync_api import sync_playwright

    outside, errors = [], []

    def guard(route):
        if route.request.url.startswith(server):
            return route.continue_()
        outside.append(route.request.url)
        return route.abort()

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
        try:
            page = browser.new_page()
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.route("**/*", guard)
            page.goto(f"{server}/docs")
            page.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
            assert "l2s gateway" in page.inner_text(".swagger-ui .info .title")
            page.wait_for_selector("text=/suites", timeout=30_000)   # the operations are listed
        finally:
            browser.close()
    assert outside == [] and errors == [], (outside, errors)


# A CommonRoad document's content is beyond what a JSON schema can say (any string is a
# schema-valid `commonroad_xml`; the server parses it and answers 422 naming what is wrong):
# only there is a 422 to a schema-valid request expected. The setting names, which the same
# operation also carries, are checked exactly by POST /suites and by the next test.
CONFIG = """
[[operations]]
include-name = "POST /scenarios"
checks.positive_data_acceptance.expected-statuses = ["2xx", "401", "403", "404", "409", "422",
                                                     "429"]
"""


def test_the_setting_pattern_is_exactly_what_the_server_accepts():
    from l2s.core.setting import SettingError, parse_setting
    from services.gateway.docs import setting_pattern

    names = [f"B{i}" for i in range(0, 2600)] + ["random", "RL", "RLA", "RL00", "RL06", "RL7",
                                                 "RL60", "RLA0", "RLA03", "RLA7", "", "B01"]
    names += [f"RL{k}" for k in range(8)] + [f"RLA{k}" for k in range(8)]
    for limit in (1, 26, 27, 343, 2500, 20000):
        pattern = re.compile(setting_pattern(limit))
        for name in names:
            try:
                accepted = parse_setting(name).candidates <= limit
            except SettingError:
                accepted = False
            assert bool(pattern.match(name)) == accepted, (limit, name)


def test_schemathesis_every_check_passes_on_every_operation(server, tmp_path):
    """`schemathesis run --checks all`, EXAMPLES_PER_OPERATION examples an operation: no
    5xx, no undocumented status, no schema-valid request refused (but CONFIG's), no invalid
    one taken."""
    (tmp_path / "schemathesis.toml").write_text(CONFIG)
    cli = shutil.which("schemathesis", path=str(Path(sys.executable).parent))
    assert cli, "schemathesis is missing from the venv (pip install -e .[dev])"
    proc = subprocess.run([cli, "run", f"{server}/openapi.json", "--checks", "all",
                           "--max-examples", str(EXAMPLES_PER_OPERATION), "--seed", "20261217",
                           "--no-color"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=900)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    assert "Tested: 8" in out or re.search(r"Tested: \d+", out), out[-2000:]
    assert httpx.get(f"{server}/healthz").status_code == 200
