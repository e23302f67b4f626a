import json
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from referencing import Registry, Resource

from l2s.net import wire

PROTO = Path(__file__).resolve().parents[1] / "proto"
TYPES = sorted(p.stem for p in (PROTO / "examples").glob("*.msgpack"))


def validator(name: str):
    resources = []
    for p in (PROTO / "schemas").glob("*.schema.json"):
        doc = json.loads(p.read_text())
        resources.append((doc["$id"], Resource.from_contents(doc)))
        resources.append((p.name, Resource.from_contents(doc)))
    registry = Registry().with_resources(resources)
    schema = json.loads((PROTO / "schemas" / f"{name}.schema.json").read_text())
    return jsonschema.Draft202012Validator(schema, registry=registry)


def test_every_message_type_has_schema_and_example():
    assert set(TYPES) == set(wire.MESSAGE_TYPES)
    for t in TYPES:
        assert (PROTO / "schemas" / f"{t}.schema.json").exists()
        assert (PROTO / "examples" / f"{t}.json").exists()


@pytest.mark.parametrize("name", TYPES)
def test_golden_example_decodes_to_its_twin_and_validates(name):
    msg = wire.decode((PROTO / "examples" / f"{name}.msgpack").read_bytes())
    twin = json.loads((PROTO / "examples" / f"{name}.json").read_text())
    assert json.loads(json.dumps(wire.to_jsonable(msg))) == twin
    validator(name).validate(twin)


def test_arrays_travel_as_typed_binary():
    raw = msgpack.unpackb((PROTO / "examples" / "observation.msgpack").read_bytes())
    ego = raw["obs"]["ego"]
    assert ego["dtype"] == "<f4" and isinstance(ego["data"], bytes)
    assert np.frombuffer(ego["data"], "<f4").shape == tuple(ego["shape"])


@pytest.mark.parametrize("payload, reason", [
    (b"\xc1\xff\x00", "not valid MessagePack"),
    (msgpack.packb([1, 2, 3]), "must be a map"),
    (msgpack.packb({"v": 99, "type": "plan"}), "schema version"),
    (msgpack.packb({"v": 1, "type": "nonsense"}), "unexpected message type"),
    (msgpack.packb({"v": 1, "type": "goal", "goal": {"dtype": "<f8", "shape": [3], "data": b"12"}}),
     "needs"),
    (msgpack.packb({"v": 1, "type": "goal", "goal": {"dtype": "object", "shape": [1], "data": b"1"}}),
     "not allowed"),
    (msgpack.packb({"v": 1, "type": "goal", "goal": {"dtype": "<f8", "shape": [2 ** 32, 2 ** 32],
                                                     "data": b""}}), "needs"),
])
def test_malformed_messages_raise_wire_errors(payload, reason):
    with pytest.raises(wire.WireError, match=reason):
        wire.decode(payload)


def test_round_trip_preserves_values_and_dtypes():
    body = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "m": np.array([1, 0], np.int8),
            "nested": [{"x": np.float64(1.5)}], "s": "ok"}
    back = wire.decode(wire.encode("goal", body))
    assert back["a"].dtype == np.float32 and back["a"].shape == (2, 3)
    assert np.array_equal(back["a"], body["a"]) and back["m"].dtype == np.int8
    assert back["nested"][0]["x"] == 1.5 and back["s"] == "ok"
