"""The HTTP API in-process (no Zenoh): validation, errors, auth, limits, and schemathesis."""
import json

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from services.gateway.app import create_app
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage

XXE = """<?xml version="1.0"?>
<!DOCTYPE commonRoad [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<commonRoad>&xxe;</commonRoad>"""
LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<commonRoad>&lol3;</commonRoad>"""


def make(tmp_path, **kw):
    s = Settings(db_path=str(tmp_path / "api.db"), **kw)
    storage = Storage(s.db_path)
    return TestClient(create_app(s, storage, Metrics())), storage


@pytest.fixture
def client(tmp_path):
    c, storage = make(tmp_path, max_body_bytes=200_000)
    yield c
    storage.close()


GOOD = {"setting": "B125", "scenario": {"suite": "test", "seed": 0, "index": 3}}


def test_accepts_a_run_and_stores_it_before_replying(client, tmp_path):
    r = client.post("/scenarios", json=GOOD)
    assert r.status_code == 202 and r.json()["status"] == "queued"
    run = client.get(f"/runs/{r.json()['run_id']}").json()
    assert run["status"] == "queued" and run["setting"] == "B125"
    assert client.get("/runs").json()[0]["id"] == r.json()["run_id"]


@pytest.mark.parametrize("body, field", [
    ({**GOOD, "setting": "B0"}, "setting"),
    ({**GOOD, "setting": "RL9"}, "setting"),
    ({**GOOD, "setting": 800}, "setting"),
    ({"setting": "B125", "scenario": {"suite": "nope", "seed": 0, "index": 1}}, "suite"),
    ({"setting": "B125", "scenario": {"suite": "test", "seed": "x", "index": 1}}, "seed"),
    ({"setting": "B125", "scenario": {"suite": "test", "seed": 0, "index": -1}}, "index"),
    ({"setting": "B125"}, "scenario"),
    ({**GOOD, "replan_steps": 0}, "replan_steps"),
    ({**GOOD, "extra": 1}, "extra"),
])
def test_bad_run_requests_are_422_naming_the_field(client, body, field):
    r = client.post("/scenarios", json=body)
    assert r.status_code == 422
    assert field in json.dumps(r.json()["detail"])


def test_a_bad_scenario_field_gets_one_error_from_its_own_kind(client):
    """The scenario union is told apart by its keys: errors name one kind's field only."""
    r = client.post("/scenarios", json={"setting": "B125", "scenario": {
        "commonroad_xml": "<x/>", "name": "bad name!"}})
    assert r.status_code == 422
    assert [e["loc"] for e in r.json()["detail"]] == [["body", "scenario", "commonroad", "name"]]
    r = client.post("/scenarios", json={**GOOD, "scenario": {**GOOD["scenario"], "seed": -1}})
    assert [e["loc"] for e in r.json()["detail"]] == [["body", "scenario", "generated", "seed"]]


@pytest.mark.parametrize("xml, reason", [
    ("<commonRoad><lanelet", "not well-formed"), (XXE, "unsafe XML"), (LAUGHS, "unsafe XML"),
    ("<html/>", "not a CommonRoad document"),
])
def test_bad_commonroad_documents_are_refused(client, xml, reason):
    r = client.post("/scenarios", json={"setting": "B800", "scenario": {"commonroad_xml": xml}})
    assert r.status_code == 422 and reason in r.json()["detail"]
    assert "commonroad_xml" in r.json()["detail"]


def test_a_real_commonroad_upload_is_accepted(tmp_path, shared_dir):
    xml = (shared_dir / "scenarios" / "commonroad" / "DEU_Flensburg-26_1_T-1.xml").read_text()
    big, storage = make(tmp_path, max_body_bytes=5_000_000)
    r = big.post("/scenarios", json={"setting": "B125", "scenario": {"commonroad_xml": xml,
                                                                     "name": "flensburg.xml"}})
    assert r.status_code == 202
    assert big.get(f"/runs/{r.json()['run_id']}").json()["scenario_name"] == "DEU_Flensburg-26_1_T-1"
    storage.close()


def test_oversized_body_is_413(client):
    r = client.post("/scenarios", content=b"{" + b" " * 300_000 + b"}",
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and "exceeds" in r.json()["detail"]


def test_oversized_chunked_body_is_413_and_small_chunked_bodies_work(client):
    def chunks(body: bytes):
        for i in range(0, len(body), 4096):
            yield body[i:i + 4096]

    big = b"{" + b" " * 300_000 + b"}"
    r = client.post("/scenarios", content=chunks(big), headers={"content-type": "application/json"})
    assert r.status_code == 413
    ok = client.post("/scenarios", content=chunks(json.dumps(GOOD).encode()),
                     headers={"content-type": "application/json"})
    assert ok.status_code == 202


def test_unknown_ids_are_404(client):
    for path in ("/runs/nope", "/runs/nope/cycles", "/suites/nope"):
        r = client.get(path)
        assert r.status_code == 404 and "nope" in r.json()["detail"]


def test_suite_validation_and_progress(client):
    assert client.post("/suites", json={"settings": ["B125", "B125"], "n": 2}).status_code == 422
    assert client.post("/suites", json={"settings": [], "n": 2}).status_code == 422
    assert client.post("/suites", json={"settings": ["B125"], "n": 0}).status_code == 422
    r = client.post("/suites", json={"settings": ["B125", "RL2"], "n": 3, "seed": 1})
    assert r.status_code == 202 and r.json()["runs"] == 6
    st = client.get(f"/suites/{r.json()['suite_id']}").json()
    assert st["total"] == 6 and st["progress"] == {"queued": 6} and not st["done"]


def test_suite_table_counts_runs_that_never_drove_as_errors(tmp_path):
    """A run the simulator rejected has no episode summary; it still is one of the n
    episodes of its setting (as an error), so the rates are not computed over fewer."""
    from l2s.sim.metrics import error_summary

    c, storage = make(tmp_path)
    try:
        sid = c.post("/suites", json={"settings": ["B125"], "n": 2, "seed": 0}).json()["suite_id"]
        first, second = [r["id"] for r in storage.suite_runs(sid)]
        storage.mark_running(first, "sim0")
        summary = {**error_summary("test-0-0000", "B125", ""), "outcome": "success",
                   "cycles": 10, "candidates": 1250, "runtime_ms": [0.3] * 10}
        summary["counts"]["feasible"] = 125
        assert storage.store_result({"run_id": first, "simulator": "sim0", "planner": "p0",
                                     "setting": "B125", "outcome": "success", "reason": "",
                                     "summary": summary, "cycles": [], "trajectory": {}})
        storage.mark_failed(second, "rejected by simulator: bad scenario")
        st = c.get(f"/suites/{sid}").json()
        assert st["done"]
        row = st["table"][0]
        assert row["episodes"] == 2 and row["success_rate"] == 0.5 and row["error_rate"] == 0.5
        assert row["samples_per_cycle"] == 125.0 and row["feasible_share"] == 0.1
    finally:
        storage.close()


def test_token_protects_every_write(tmp_path):
    c, storage = make(tmp_path, api_token="s3cret")
    assert c.post("/scenarios", json=GOOD).status_code == 401
    assert c.post("/suites", json={"settings": ["B125"], "n": 1}).status_code == 401
    assert c.post("/scenarios", json=GOOD, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert c.post("/scenarios", json=GOOD, headers={"Authorization": "Bearer s3cret"}).status_code == 202
    assert c.get("/runs").status_code == 200           # reads stay open
    storage.close()


def test_health_and_metrics_without_a_bus(client):
    h = client.get("/healthz").json()
    assert h["status"] == "degraded" and h["database"] == "ok" and h["bus"] == "no bus attached"
    m = client.get("/metrics")
    assert m.status_code == 200 and "l2s_queue_depth" in m.text


def test_health_is_degraded_when_the_bus_has_no_router(tmp_path):
    """Every service listed, but the router out of reach: degraded, with the reason."""
    s = Settings(db_path=str(tmp_path / "h.db"))
    storage = Storage(s.db_path)
    state = {"bus": None}
    app = create_app(s, storage, Metrics(), alive=lambda service: [f"{service}0"],
                     bus_status=lambda: state["bus"])
    c = TestClient(app)
    assert c.get("/healthz").json()["status"] == "ok"
    state["bus"] = "no router connected (tcp/127.0.0.1:7447)"
    h = c.get("/healthz").json()
    assert h["status"] == "degraded" and h["bus"] == state["bus"]
    assert h["services"]["planner"] == ["planner0"]
    storage.close()


def test_openapi_documents_errors(client):
    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/scenarios"]["post"]["responses"]
    assert {"202", "401", "413", "422"} <= set(post)
    assert "404" in spec["paths"]["/runs/{run_id}"]["get"]["responses"]


def _schema():
    import tempfile
    from pathlib import Path

    tmp = Path(tempfile.mkdtemp())
    s = Settings(db_path=str(tmp / "fuzz.db"), max_body_bytes=100_000)
    app = create_app(s, Storage(s.db_path), Metrics())
    return schemathesis.openapi.from_asgi("/openapi.json", app)


schema = _schema()


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
def test_schemathesis_finds_no_server_error(case):
    response = case.call()
    assert response.status_code < 500, (case.method, case.path, response.text[:300])


# --------------------------------------------------------------------------- quotas
def test_quotas_are_4xx_naming_the_limit(tmp_path):
    c, storage = make(tmp_path, max_candidates=2500, max_suite_n=5, max_queued_runs=6)
    try:
        r = c.post("/scenarios", json={**GOOD, "setting": "B2501"})
        assert r.status_code == 422 and "L2S_MAX_CANDIDATES" in json.dumps(r.json())
        assert r.json()["detail"][0]["loc"] == ["body", "setting"]
        assert c.post("/scenarios", json={**GOOD, "setting": "RL6"}).status_code == 202  # 2197
        r = c.post("/suites", json={"settings": ["B125", "B20000"], "n": 1})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "settings", 1]
        r = c.post("/suites", json={"settings": ["B125"], "n": 6})
        assert r.status_code == 422 and "L2S_MAX_SUITE_N" in r.json()["detail"][0]["msg"]
        assert c.post("/suites", json={"settings": ["B125"], "n": 5}).status_code == 202
        r = c.post("/suites", json={"settings": ["B125"], "n": 1})        # 6 queued already
        assert r.status_code == 429 and "L2S_MAX_QUEUED_RUNS" in r.json()["detail"]
        assert c.post("/scenarios", json=GOOD).status_code == 429
        assert storage.counts() == {"queued": 6}                          # nothing half-added
    finally:
        storage.close()


def test_quota_defaults_refuse_the_flood_of_the_issue(client):
    """10 settings x n=1000 (10,000 runs) is over the default queue bound, B20000 over the
    default candidate bound."""
    settings = ["B1", "B2", "B3", "B4", "B5", "B6", "B7", "B8", "B9", "B10"]
    assert client.post("/suites", json={"settings": settings, "n": 1000}).status_code == 429
    assert client.post("/scenarios", json={**GOOD, "setting": "B20000"}).status_code == 422


def test_a_repeated_query_value_and_an_unparsable_body_are_documented_errors(client):
    r = client.get("/runs", params=[("offset", "1"), ("offset", "2")])
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "offset"]
    r = client.post("/scenarios", content=b"\xff{", headers={"content-type": "application/json"})
    assert r.status_code == 400
    spec = client.get("/openapi.json").json()
    assert "400" in spec["paths"]["/scenarios"]["post"]["responses"]
    setting = spec["components"]["schemas"]["RunRequest"]["properties"]["setting"]
    assert "pattern" in setting and not __import__("re").match(setting["pattern"], "")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e300"])
def test_non_finite_or_absurd_obstacle_coordinates_are_422_naming_the_obstacle(client, value):
    from l2s.tools.bench_upload import FIRST_ID, documents

    _, xml = documents(1)
    bad = xml.replace("<x>-2000.0</x>", f"<x>{value}</x>", 1)
    assert bad != xml
    r = client.post("/scenarios", json={"setting": "B125", "scenario": {"commonroad_xml": bad}})
    assert r.status_code == 422, r.text
    assert f"obstacle {FIRST_ID}: x = " in r.json()["detail"], r.json()


def test_a_non_finite_initial_state_is_422_naming_the_planning_problem(client):
    from l2s.tools.bench_upload import documents

    plain, _ = documents(0)
    cut = plain.index("<planningProblem")
    head, problem = plain[:cut], plain[cut:]
    start = problem.index("<x>") + 3
    bad = head + problem[:start] + "nan" + problem[problem.index("</x>", start):]
    r = client.post("/scenarios", json={"setting": "B125", "scenario": {"commonroad_xml": bad}})
    assert r.status_code == 422, r.text
    assert "planning problem 1 initial state: x = nan" in r.json()["detail"], r.json()
