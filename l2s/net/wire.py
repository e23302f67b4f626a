"""MessagePack encoding of every l2s message (the contract is proto/: topics and schemas).

Every message is a map with `v` (schema version) and `type`. NumPy arrays travel as typed
binary: a map {"dtype": "<f8" | "<f4" | "|u1" | "|i1" | "<i2" | "<i8" | "|b1", "shape": [...], "data": <bin>} (little
endian, C order), so a tool in any language can rebuild them without parsing float lists.
Decoding validates the version and type and raises WireError with the reason; subscribers
log and drop such messages instead of crashing.
"""
from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

SCHEMA_VERSION = 1
ALLOWED_DTYPES = {"<f8", "<f4", "|u1", "|i1", "<i2", "<i8", "|b1"}
MESSAGE_TYPES = ("start", "start_reply", "scene", "observation", "goal", "plan", "candidates",
                 "result", "results", "ack", "ack_reply")
MAX_MESSAGE_BYTES = 64 * 1024 * 1024


class WireError(ValueError):
    """A message that is not valid MessagePack or breaks the contract."""


def _is_array(obj) -> bool:
    return isinstance(obj, dict) and set(obj) == {"dtype", "shape", "data"}


def _pack(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        if arr.dtype == np.bool_:
            arr = arr.astype(np.uint8)
        dt = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        arr = arr.astype(dt, copy=False)
        return {"dtype": dt.str, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, dict):
        return {str(k): _pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_pack(v) for v in obj]
    return obj


def _unpack(obj: Any) -> Any:
    if _is_array(obj):
        dt = obj["dtype"]
        if dt not in ALLOWED_DTYPES:
            raise WireError(f"array dtype {dt!r} not allowed (one of {sorted(ALLOWED_DTYPES)})")
        shape = obj["shape"]
        if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
            raise WireError(f"array shape must be a list of non-negative ints, got {shape!r}")
        data = obj["data"]
        if not isinstance(data, (bytes, bytearray)):
            raise WireError("array data must be binary")
        n = math.prod(shape)
        if len(data) != n * np.dtype(dt).itemsize:
            raise WireError(f"array data has {len(data)} bytes, shape {shape} of {dt} needs "
                            f"{n * np.dtype(dt).itemsize}")
        return np.frombuffer(data, dtype=dt).reshape(shape).copy()
    if isinstance(obj, dict):
        return {k: _unpack(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unpack(v) for v in obj]
    return obj


def encode(msg_type: str, body: dict) -> bytes:
    if msg_type not in MESSAGE_TYPES:
        raise WireError(f"unknown message type {msg_type!r}")
    return msgpack.packb(_pack({"v": SCHEMA_VERSION, "type": msg_type, **body}),
                         use_bin_type=True)


def decode(payload: bytes, expect: str | tuple[str, ...] | None = None) -> dict:
    """Bytes -> message dict (arrays as NumPy); WireError on any violation."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {len(payload)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise WireError(f"not valid MessagePack ({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict):
        raise WireError(f"message must be a map, got {type(raw).__name__}")
    if raw.get("v") != SCHEMA_VERSION:
        raise WireError(f"schema version {raw.get('v')!r} not supported (expected {SCHEMA_VERSION})")
    kind = raw.get("type")
    wanted = (expect,) if isinstance(expect, str) else expect
    if kind not in MESSAGE_TYPES or (wanted and kind not in wanted):
        raise WireError(f"unexpected message type {kind!r}" + (f" (expected {wanted})" if wanted else ""))
    try:
        return _unpack(raw)
    except WireError:
        raise
    except (ValueError, TypeError, OverflowError, MemoryError) as exc:
        raise WireError(f"malformed array ({type(exc).__name__}: {exc})") from None


def require(msg: dict, *fields: str) -> None:
    missing = [f for f in fields if f not in msg]
    if missing:
        raise WireError(f"{msg.get('type')} message lacks field(s) {missing}")


def to_jsonable(obj: Any) -> Any:
    """Arrays -> {"dtype", "shape", "data": nested lists} for the JSON twins and logs."""
    if isinstance(obj, np.ndarray):
        return {"dtype": obj.dtype.str, "shape": list(obj.shape), "data": obj.tolist()}
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, bytes):
        return {"bytes": len(obj)}
    return obj
