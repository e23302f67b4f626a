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
    old = {"gen": {"suite": "test", "seed": 0, "index": 5},
           "cr": {"commonroad_xml": "<commonRoad/>", "name": None}}
    with storage.lock:
        storage.db.executemany(
            "INSERT INTO runs (id, setting, scenario, status, created_at) VALUES"
            " (?, 'B125', ?, 'queued', 1.0)", [(k, json.dumps(v)) for k, v in old.items()])
    starts = dispatched(dispatcher, bus)
    assert starts["gen"]["scenario"] == {"kind": "generated", "suite": "test", "seed": 0,
                                         "index": 5}
    assert starts["cr"]["scenario"] == {"kind": "commonroad", "xml": b"<commonRoad/>",
                                        "name": messages.UPLOAD_NAME}
    assert client.get("/runs/cr").json()["scenario"] == {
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
