"""The gateway keeps a run's scenario as the start message carries it: stored by the API,
forwarded unchanged by the dispatcher (no Zenoh: a fake bus records the start query), shown
without the document by GET /runs/{id}; rows written before that are still served."""
import json
import threading

import pytest
from fastapi.testclient import TestClient
from test_proto import validator

from l2s.net import messages, wire
from services.gateway.app import create_app
from services.gateway.dispatch import Dispatcher
from services.gateway.metrics import Metrics
from services.gateway.settings import Settings
from services.gateway.storage import Storage


class RecordingBus:
    """Just enough of l2s.net.bus.Bus for a Dispatcher: one simulator that accepts all."""

    def __init__(self):
        self.stop = threading.Event()
        self.starts: list[dict] = []

    def watch_alive(self, _service, callback):
        callback("sim0", True)

    def query(self, key, payload=None, timeout=2.0):
        if not key.endswith("/start"):
            return []
        msg = wire.decode(payload, "start")
        self.starts.append(msg)
        return [messages.start_reply(run_id=msg["run_id"], accepted=True)]

    def log(self, *_a, **_k):
        pass


@pytest.fixture
def gateway(tmp_path):
    settings = Settings(db_path=str(tmp_path / "gw.db"), max_body_bytes=5_000_000)
    storage, metrics = Storage(settings.db_path), Metrics()
    bus = RecordingBus()
    yield TestClient(create_app(settings, storage, metrics)), storage, Dispatcher(bus, storage,
                                                                                  metrics), bus
    storage.close()


def dispatched(dispatcher, bus) -> dict:
    """The start messages the dispatcher sends for the queued runs, by run id."""
    dispatcher.dispatch()
    for msg in bus.starts:
        validator("start").validate(wire.to_jsonable(msg))
    return {m["run_id"]: m for m in bus.starts}


def test_an_uploaded_document_is_stored_and_forwarded_in_its_wire_form(gateway, shared_dir):
    client, storage, dispatcher, bus = gateway
    xml = (shared_dir / "scenarios" / "commonroad" / "DEU_Flensburg-26_1_T-1.xml").read_text()
    run_id = client.post("/scenarios", json={"setting": "B800", "replan_steps": 2, "scenario": {
        "commonroad_xml": xml, "name": "flensburg.xml"}}).json()["run_id"]
    spec = {"kind": "commonroad", "xml": xml.encode(), "name": "flensburg.xml"}
    assert storage.queued(10)[0]["scenario"] == spec
    start = dispatched(dispatcher, bus)[run_id]
    assert start["scenario"] == spec and start["setting"] == "B800" and start["replan_steps"] == 2
    run = client.get(f"/runs/{run_id}").json()
    assert run["status"] == "running"
    assert run["scenario"] == {"kind": "commonroad", "name": "flensburg.xml",
                               "xml_bytes": len(xml.encode())}


def test_generated_scenarios_of_runs_and_suites_are_forwarded_as_stored(gateway):
    client, storage, dispatcher, bus = gateway
    one = client.post("/scenarios", json={"setting": "B125", "scenario": {
        "suite": "val", "seed": 3, "index": 7}}).json()["run_id"]
    suite = client.post("/suites", json={"settings": ["RL2"], "n": 2, "seed": 1}).json()
    starts = dispatched(dispatcher, bus)
    assert starts[one]["scenario"] == {"kind": "generated", "suite": "val", "seed": 3, "index": 7}
    ids = [r["id"] for r in storage.suite_runs(suite["suite_id"])]
    assert sorted(starts[i]["scenario"]["index"] for i in ids) == [0, 1]
    assert all(starts[i]["scenario"]["seed"] == 1 and starts[i]["setting"] == "RL2" for i in ids)
    assert client.get(f"/runs/{one}").json()["scenario"] == starts[one]["scenario"]


def test_rows_stored_before_the_wire_form_are_still_dispatched_and_shown(gateway):
    """Databases written by earlier gateways hold the HTTP request's scenario as JSON."""
    client, storage, dispatcher, bus = gateway
    gen, cr = "0a" * 16, "0c" * 16           # run ids in the gateway's format
    old = {gen: {"suite": "test", "seed": 0, "index": 5},
           cr: {"commonroad_xml": "<commonRoad/>", "name": None}}
    with storage.lock:
        storage.db.executemany(
            "INSERT INTO runs (id, setting, scenario, status, created_at) VALUES"
            " (?, 'B125', ?, 'queued', 1.0)", [(k, json.dumps(v)) for k, v in old.items()])
    starts = dispatched(dispatcher, bus)
    assert starts[gen]["scenario"] == {"kind": "generated", "suite": "test", "seed": 0,
                                         "index": 5}
    assert starts[cr]["scenario"] == {"kind": "commonroad", "xml": b"<commonRoad/>",
                                        "name": messages.UPLOAD_NAME}
    assert client.get(f"/runs/{cr}").json()["scenario"] == {
        "kind": "commonroad", "name": messages.UPLOAD_NAME, "xml_bytes": 13}


def test_every_write_is_guarded_and_documents_its_errors(tmp_path):
    """The routes are declared per resource: none may lose the token check or its errors."""
    settings = Settings(db_path=str(tmp_path / "gw.db"), api_token="tok")
    storage = Storage(settings.db_path)
    try:
        client = TestClient(create_app(settings, storage, Metrics()))
        paths = client.get("/openapi.json").json()["paths"]
        posts = [p for p, ops in paths.items() if "post" in ops]
        assert sorted(posts) == ["/scenarios", "/suites"]
        for path in posts:
            assert {"202", "401", "413", "422"} <= set(paths[path]["post"]["responses"]), path
            assert client.post(path, json={}).status_code == 401, path
        for path in (p for p in paths if "{" in p):
            assert "404" in paths[path]["get"]["responses"], path
    finally:
        storage.close()


# ------------------------------------------------------------------ the viewer (/ui), no bus
def candidates_message(run_id: str, cycle: int) -> bytes:
    import numpy as np
    rng = np.random.default_rng(cycle)
    return messages.candidates(run_id=run_id, cycle=cycle, planner="plan0", setting="B125",
                               origin=(5.0, 0.0), xy=rng.uniform(0, 40, (125, 7, 2)),
                               classes=np.arange(125) % 5, chosen=np.zeros((7, 2)))


def test_store_candidates_travels_to_the_simulator_only_when_asked(gateway):
    client, storage, dispatcher, bus = gateway
    with_sets = client.post("/suites", json={"settings": ["B125"], "n": 1,
                                             "store_candidates": True}).json()
    plain = client.post("/scenarios", json={"setting": "B1", "scenario": {
        "suite": "test", "seed": 0, "index": 2}}).json()["run_id"]
    sent = dispatched(dispatcher, bus)
    kept = [i for i, m in sent.items() if m.get("keep_candidates") is True]
    assert len(kept) == 1 and storage.run(kept[0])["suite_id"] == with_sets["suite_id"]
    assert "keep_candidates" not in sent[plain]
    bad = client.post("/scenarios", json={"setting": "B1", "store_candidates": "maybe",
                                          "scenario": {"suite": "test", "seed": 0, "index": 2}})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "store_candidates"]


def test_candidate_sets_are_stored_for_runs_that_asked_and_served_in_metres(gateway):
    client, storage, _, _ = gateway
    keep = client.post("/scenarios", json={"setting": "B125", "store_candidates": True,
                                           "scenario": {"suite": "test", "seed": 0, "index": 1}})
    plain = client.post("/scenarios", json={"setting": "B125", "scenario": {
        "suite": "test", "seed": 0, "index": 1}})
    keep, plain = keep.json()["run_id"], plain.json()["run_id"]
    raw = candidates_message(keep, 4)
    assert storage.store_candidates(keep, 4, raw)
    assert not storage.store_candidates(plain, 4, candidates_message(plain, 4))   # not asked
    assert not storage.store_candidates("no-such-run", 4, raw)
    got = client.get(f"/ui/api/runs/{keep}/candidates/4").json()
    want = messages.candidate_metres(wire.decode(raw, "candidates"))
    assert len(got["xy"]) == 125 and abs(got["xy"][7][3][0] - want[7, 3, 0]) <= 0.05 + 1e-9
    assert got["classes"][:5] == [0, 1, 2, 3, 4] and got["proposal"] is None
    replay = client.get(f"/ui/api/runs/{keep}/replay").json()
    assert replay["candidate_cycles"] == [4] and replay["candidate_bytes"] == len(raw)
    assert replay["trajectory"] == {} and replay["run"]["keep_candidates"] is True
    missing = client.get(f"/ui/api/runs/{keep}/candidates/5")
    assert missing.status_code == 404 and "cycle 5" in missing.json()["detail"]
    scene = client.get(f"/ui/api/runs/{plain}/scene").json()["scene"]
    assert scene["name"] == "test-0-0001" and scene["lanes"] and scene["obstacles"]
    assert all(len(o["poses"][0]) == 3 for o in scene["obstacles"])


def test_viewer_reads_are_open_and_unknown_ids_get_a_404_page(tmp_path):
    settings = Settings(db_path=str(tmp_path / "gw.db"), api_token="tok")
    storage = Storage(settings.db_path)
    try:
        client = TestClient(create_app(settings, storage, Metrics()))
        for path in ("/ui", "/ui/runs", "/ui/static/viewer.js", "/ui/static/viewer.css",
                     "/ui/api/suites"):
            assert client.get(path).status_code == 200, path
        page = client.get("/ui/runs/<script>x")
        assert page.status_code == 404 and "No run" in page.text and "<script>x" not in page.text
        assert client.get("/ui/suites/abc").status_code == 404
        assert client.get("/ui/api/runs/abc/replay").status_code == 404
        r = client.post("/scenarios", json={"setting": "B1", "scenario": {
            "suite": "test", "seed": 0, "index": 0}}, headers={"Authorization": "Bearer tok"})
        run_id = r.json()["run_id"]
        assert client.get(f"/ui/runs/{run_id}").status_code == 200
        storage.mark_failed(run_id, "test: ended")
        # an ended run's stream says so and ends (no bus needed)
        with client.stream("GET", f"/ui/api/runs/{run_id}/events") as resp:
            body = "".join(resp.iter_text())
        assert "event: status" in body and "event: end" in body and '"failed"' in body
    finally:
        storage.close()


def test_a_database_from_before_the_viewer_gets_the_candidates_column(tmp_path):
    import sqlite3
    path = str(tmp_path / "old.db")
    db = sqlite3.connect(path)
    db.executescript("CREATE TABLE runs (id TEXT PRIMARY KEY, suite_id TEXT, setting TEXT NOT "
                     "NULL, scenario TEXT NOT NULL, replan_steps INTEGER NOT NULL DEFAULT 1, "
                     "status TEXT NOT NULL, outcome TEXT, reason TEXT, simulator TEXT, planner "
                     "TEXT, scenario_name TEXT, created_at REAL NOT NULL, dispatched_at REAL, "
                     "finished_at REAL, summary TEXT, trajectory TEXT, attempts INTEGER DEFAULT 0);"
                     "INSERT INTO runs (id, setting, scenario, status, created_at) VALUES "
                     "('old', 'B1', '{\"suite\": \"test\", \"seed\": 0, \"index\": 0}', "
                     "'finished', 1.0);")
    db.commit()
    db.close()
    storage = Storage(path)
    try:
        assert storage.run("old")["keep_candidates"] == 0
        assert storage.runs()[0]["keep_candidates"] == 0
    finally:
        storage.close()
