"""Every message of proto/ built and read in one place.

A builder per message type takes plain values (numbers, strings, arrays, dicts) by keyword
and returns the encoded message, so each message's field names and types are written once
instead of as a dict literal at every sender. Optional fields some senders leave out (a plan's
`timing`, a goal's timestamps, the outbox's `held` ids) are omitted when left at None.

A reader per message a service receives checks the fields that receiver relies on and raises
`wire.WireError` naming the field (`plan.cycle must be an integer, got str`); the bus logs
and drops such a message, so one misshapen message never fails a run or a batch.

The library's types stay out of this module (it must not import the planner, the simulator
or the world model): the services turn their Run, Episode or result into the arguments.
"""
from __future__ import annotations

import inspect
import re
import uuid
from collections.abc import Callable, Mapping

import numpy as np

from l2s.core.action import AGENT_DOMAINS
from l2s.core.outcomes import CANDIDATE_CLASSES
from l2s.net import wire

GOAL_KEYS = ("s_lo", "s_hi", "d_lo", "d_hi", "t_lo", "t_hi")
EGO_START_KEYS = ("x", "y", "psi", "v")
UPLOAD_NAME = "upload.xml"          # a CommonRoad upload's label when the sender gave none
CANDIDATE_UNIT_M = 0.1              # candidate poses travel as int16 decimetres from `origin`
CANDIDATE_MAX_M = 3000.0            # |offset| an int16 of decimetres can hold (clipped beyond)

# Every id that becomes a key-expression chunk is checked against one of these before any
# key is built from it: Zenoh refuses "", "a//b", "a#b", "a?b" as keys, and "*", "**" or
# "x/y" would be wildcards or extra levels that address other runs' topics.
RUN_ID_RE = re.compile(r"[0-9a-f]{32}")          # the gateway's ids: uuid4().hex
REPLICA_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")   # a replica id (L2S_REPLICA)

BUILDERS: dict[str, Callable[..., bytes]] = {}


def new_run_id() -> str:
    """A fresh run (or suite) id in the one format every service accepts."""
    return uuid.uuid4().hex


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:37]}... ({len(text)} chars)"


def check_run_id(value, where: str = "run_id") -> str:
    """`value` if it is a run id in the gateway's format (32 lowercase hex digits), else
    WireError naming `where`: the one check every handler applies before using an id."""
    if not isinstance(value, str) or not RUN_ID_RE.fullmatch(value):
        raise wire.WireError(f"{where} must be a run id (32 lowercase hex digits), "
                             f"got {_shown(value)}")
    return value


def check_replica(value, where: str = "replica") -> str:
    """`value` if it is a replica id (1-64 of letters, digits, '_', '.', '-'), else
    WireError: a replica id is one chunk of the keys a service queries (l2s/sim/<id>/...)."""
    if not isinstance(value, str) or not REPLICA_RE.fullmatch(value):
        raise wire.WireError(f"{where} must be a replica id (1-64 letters, digits, '_', '.' "
                             f"or '-'), got {_shown(value)}")
    return value


def _builder(fn: Callable[..., bytes]) -> Callable[..., bytes]:
    """Register fn as the builder of the message type it is named after."""
    assert fn.__name__ in wire.MESSAGE_TYPES, fn.__name__
    BUILDERS[fn.__name__] = fn
    return fn


def _optional(body: dict, **fields) -> dict:
    body.update({k: v for k, v in fields.items() if v is not None})
    return body


def _floats(values: Mapping, keys: tuple[str, ...]) -> dict[str, float]:
    return {k: float(values[k]) for k in keys}


# ------------------------------------------------------------------ scenario specs
def generated_scenario(*, suite: str, seed: int, index: int) -> dict:
    """The `start` message's scenario for a generated suite's scenario."""
    return {"kind": "generated", "suite": str(suite), "seed": int(seed), "index": int(index)}


def commonroad_scenario(*, xml: bytes | str, name: str | None = None) -> dict:
    """The `start` message's scenario for a CommonRoad document (bin on the wire)."""
    return {"kind": "commonroad", "xml": xml.encode() if isinstance(xml, str) else bytes(xml),
            "name": str(name or UPLOAD_NAME)}


def read_scenario(spec) -> dict:
    """A scenario spec checked and in its canonical form (see the builders above)."""
    if not isinstance(spec, Mapping):
        raise wire.WireError(f"scenario must be a map, got {type(spec).__name__}")
    kind = spec.get("kind")
    if kind == "generated":
        suite = _get(spec, "suite", str, "a string", "scenario")
        seed = _get(spec, "seed", _is_int, "an integer", "scenario")
        index = _get(spec, "index", _is_int, "an integer", "scenario")
        return generated_scenario(suite=suite, seed=seed, index=index)
    if kind == "commonroad":
        xml = _get(spec, "xml", (bytes, bytearray, str), "a CommonRoad document", "scenario")
        name = spec.get("name")
        if name is not None and not isinstance(name, str):
            raise wire.WireError(f"scenario.name must be a string, got {type(name).__name__}")
        return commonroad_scenario(xml=xml, name=name)
    raise wire.WireError(f"scenario.kind must be generated or commonroad, got {kind!r}")


# ------------------------------------------------------------------------ builders
@_builder
def start(*, run_id: str, setting: str, scenario: dict, replan_steps: int = 1,
          keep_candidates: bool = False) -> bytes:
    """gateway -> simulator: start one run (scenario from generated_/commonroad_scenario).
    `keep_candidates`: the planner publishes each cycle's candidate set (sent only when
    true, so the default run's messages stay as they were)."""
    return wire.encode("start", _optional({"run_id": str(run_id), "setting": str(setting),
                                           "replan_steps": int(replan_steps),
                                           "scenario": read_scenario(scenario)},
                                          keep_candidates=True if keep_candidates else None))


@_builder
def start_reply(*, run_id: str, accepted: bool, busy: bool = False,
                error: str | None = None) -> bytes:
    return wire.encode("start_reply", {"run_id": str(run_id), "accepted": bool(accepted),
                                       "busy": bool(busy), "error": error})


@_builder
def scene(*, run_id: str, setting: str, scenario: str, simulator: str, planner: str, dt: float,
          time_limit: float, reference: np.ndarray, road_left: np.ndarray,
          road_right: np.ndarray, goal: Mapping, lanes: list[Mapping], obstacles: list[Mapping],
          ego_start: Mapping, planner_seed: int,
          planner_config: Mapping | None = None, keep_candidates: bool = False) -> bytes:
    """simulator -> all, once per run. `reference` (N, 2) is Gamma's polyline, the road
    bounds lie on its 0.2 m grid; goal has GOAL_KEYS; each lane id, center, left, right;
    each obstacle id, length, width; ego_start EGO_START_KEYS. `planner_config`: the run's
    PlannerConfig (`to_dict`) when it is not the default one (CommonRoad runs plan the KS
    vehicle's rear axle), left out otherwise. `keep_candidates` (sent only when true): the
    planner publishes a `candidates` message every cycle of this run."""
    return wire.encode("scene", _optional({
        "run_id": str(run_id), "setting": str(setting), "scenario": str(scenario),
        "simulator": str(simulator), "planner": str(planner), "dt": float(dt),
        "time_limit": float(time_limit), "reference": np.asarray(reference, float),
        "road_left": np.asarray(road_left, float), "road_right": np.asarray(road_right, float),
        "goal": _floats(goal, GOAL_KEYS),
        "lanes": [{"id": int(ln["id"]), "center": np.asarray(ln["center"], float),
                   "left": np.asarray(ln["left"], float), "right": np.asarray(ln["right"], float)}
                  for ln in lanes],
        "obstacles": [{"id": int(o["id"]), "length": float(o["length"]),
                       "width": float(o["width"])} for o in obstacles],
        "ego_start": _floats(ego_start, EGO_START_KEYS),
        "planner_seed": int(planner_seed),
    }, planner_config=None if planner_config is None else dict(planner_config),
        keep_candidates=True if keep_candidates else None))


@_builder
def observation(*, run_id: str, cycle: int, t: float, setting: str, simulator: str,
                planner: str, reward: float, ego_frenet, desired_speed: float,
                poses: np.ndarray, dims: np.ndarray, obs: Mapping[str, np.ndarray],
                sent_at: float, max_proposal_speed: float | None = None,
                action_domain=None, arrival=None, fallback_domain=None) -> bytes:
    """simulator -> planner, world model, every cycle: the planning problem (ego_frenet
    (s, s_dot, s_ddot, d, d_dot, d_ddot), obstacle predictions, the scenario's bound on an
    RL proposal's speed where it has one, the cycle's action domain (2, 3) where it is not
    the paper's, the goal's arrival box (10,: problem.Arrival.FIELDS) where the run has
    one, a second domain (2, 3) for the uniform fallback where the run has one) and the
    features `obs`."""
    return wire.encode("observation", _optional({
        "run_id": str(run_id), "cycle": int(cycle), "t": float(t), "setting": str(setting),
        "simulator": str(simulator), "planner": str(planner), "is_first": int(cycle) == 0,
        "reward": float(reward), "ego_frenet": np.asarray(ego_frenet, float),
        "desired_speed": float(desired_speed),
        "predictions": {"poses": np.asarray(poses), "dims": np.asarray(dims)},
        "obs": dict(obs), "sent_at": float(sent_at),
    }, max_proposal_speed=None if max_proposal_speed is None else float(max_proposal_speed),
        action_domain=None if action_domain is None else np.asarray(action_domain, float),
        arrival=None if arrival is None else np.asarray(arrival, float),
        fallback_domain=None if fallback_domain is None else np.asarray(fallback_domain, float)))


@_builder
def goal(*, run_id: str, cycle: int, planner: str, goal: np.ndarray, checkpoint: str,
         batch: int, inference_ms: float, received_at: float | None = None,
         sent_at: float | None = None, agent_domain: str | None = None) -> bytes:
    """world model -> planner, every RL cycle: the goal (d, s_dot, tau); `agent_domain`:
    where the agent proposes on CommonRoad runs ("scene"; absent: the paper's domain)."""
    return wire.encode("goal", _optional(
        {"run_id": str(run_id), "cycle": int(cycle), "planner": str(planner),
         "goal": np.asarray(goal, float), "checkpoint": str(checkpoint), "batch": int(batch),
         "inference_ms": float(inference_ms)},
        received_at=received_at, sent_at=sent_at,
        agent_domain=None if agent_domain in (None, "paper") else str(agent_domain)))


@_builder
def plan(*, run_id: str, cycle: int, planner: str, trajectory: Mapping | None = None,
         stats: Mapping | None = None, error: str | None = None,
         timing: Mapping | None = None) -> bytes:
    """planner -> simulator, every cycle: the trajectory and statistics, or (error given)
    the reason there is none."""
    ok = error is None
    if ok and (trajectory is None or stats is None):
        raise ValueError("a plan without an error needs trajectory and stats")
    return wire.encode("plan", _optional(
        {"run_id": str(run_id), "cycle": int(cycle), "planner": str(planner), "ok": ok,
         "error": None if ok else str(error),
         "trajectory": {k: np.asarray(v, float) for k, v in trajectory.items()} if ok else {},
         "stats": dict(stats) if ok else {}},
        timing=dict(timing) if timing is not None else None))


def _decimetres(xy, origin: np.ndarray) -> np.ndarray:
    off = (np.asarray(xy, float) - origin) / CANDIDATE_UNIT_M
    lim = CANDIDATE_MAX_M / CANDIDATE_UNIT_M
    return np.round(np.clip(np.nan_to_num(off, nan=0.0), -lim, lim)).astype("<i2")


@_builder
def candidates(*, run_id: str, cycle: int, planner: str, setting: str, origin, xy,
               classes, chosen, proposal: int | None = None, fallback: str = "none") -> bytes:
    """planner -> gateway, tools, every cycle of a run that asked for it: the setting's
    candidate set for a viewer. `xy` (N, P, 2) metres (each candidate downsampled to P
    poses), `classes` (N,) codes of core.outcomes.CANDIDATE_CLASSES, `chosen` (Q, 2) the
    executed plan, `proposal` the index of the agent's own goal (RL settings). Poses travel
    as int16 decimetres from `origin` (4 bytes a pose), so a B800 cycle is ~23 kB."""
    origin = np.asarray(origin, float).reshape(2)
    xy = np.asarray(xy, float)
    if xy.ndim != 3 or xy.shape[2] != 2:
        raise ValueError(f"candidates xy must be (N, P, 2), got {xy.shape}")
    return wire.encode("candidates", _optional(
        {"run_id": str(run_id), "cycle": int(cycle), "planner": str(planner),
         "setting": str(setting), "origin": origin, "unit_m": CANDIDATE_UNIT_M,
         "xy": _decimetres(xy, origin), "classes": np.asarray(classes).astype("|u1"),
         "chosen": _decimetres(np.asarray(chosen, float).reshape(-1, 2), origin),
         "fallback": str(fallback)},
        proposal=None if proposal is None else int(proposal)))


def result_body(*, run_id: str, simulator: str, planner: str, setting: str, scenario: str,
                outcome: str, reason: str, summary: Mapping, cycles: list, trajectory: Mapping,
                started_at: float, finished_at: float) -> dict:
    """A run's result as a map: what `result` publishes and the outbox (`results`) holds."""
    return {"run_id": str(run_id), "simulator": str(simulator), "planner": str(planner),
            "setting": str(setting), "scenario": str(scenario), "outcome": outcome,
            "reason": str(reason), "summary": dict(summary), "cycles": list(cycles),
            "trajectory": dict(trajectory), "started_at": float(started_at),
            "finished_at": float(finished_at)}


@_builder
def result(**fields) -> bytes:
    """simulator -> gateway, tools, once per run; the fields of result_body (pass a body
    back with `result(**body)`)."""
    return wire.encode("result", result_body(**fields))


result.__signature__ = inspect.signature(result_body)


@_builder
def results(*, simulator: str, results: list[dict], held: list[str] | None = None) -> bytes:
    """A simulator's outbox: unacknowledged result bodies and the ids of every run it holds."""
    return wire.encode("results", _optional({"simulator": str(simulator), "results": list(results)},
                                            held=[str(i) for i in held] if held is not None
                                            else None))


@_builder
def ack(*, run_ids: list[str]) -> bytes:
    return wire.encode("ack", {"run_ids": [str(i) for i in run_ids]})


@_builder
def ack_reply(*, acked: int) -> bytes:
    return wire.encode("ack_reply", {"acked": int(acked)})


# ------------------------------------------------------------------------- readers
def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not _is_bool(v)


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not _is_bool(v)


def _is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def _get(msg: Mapping, name: str, check, what: str, where: str):
    """msg[name] if it passes check (a type, tuple of types or predicate), else WireError."""
    if name not in msg:
        raise wire.WireError(f"{where}.{name} is missing")
    value = msg[name]
    ok = isinstance(value, check) if isinstance(check, (type, tuple)) else check(value)
    if not ok:
        raise wire.WireError(f"{where}.{name} must be {what}, got {type(value).__name__}")
    return value


def _text(msg, name, where):
    return _get(msg, name, lambda v: isinstance(v, str) and v != "", "a non-empty string", where)


def _run_id(msg: Mapping, where: str) -> str:
    if "run_id" not in msg:
        raise wire.WireError(f"{where}.run_id is missing")
    return check_run_id(msg["run_id"], f"{where}.run_id")


def _replica(msg: Mapping, name: str, where: str) -> str:
    if name not in msg:
        raise wire.WireError(f"{where}.{name} is missing")
    return check_replica(msg[name], f"{where}.{name}")


def _array(msg: Mapping, name: str, where: str, shape: tuple | None = None) -> np.ndarray:
    """A numeric array field; shape entries of None match any length."""
    value = _get(msg, name, lambda v: isinstance(v, np.ndarray) and v.dtype.kind in "biuf",
                 "a numeric array", where)
    if shape is not None and (value.ndim != len(shape) or any(
            want is not None and got != want for got, want in zip(value.shape, shape))):
        want = tuple("n" if s is None else s for s in shape)
        raise wire.WireError(f"{where}.{name} has shape {value.shape}, expected {want}")
    return value


def _expect(msg, kind: str) -> Mapping:
    """Queries are decoded without an expected type: check it here."""
    if not isinstance(msg, Mapping) or msg.get("type") != kind:
        raise wire.WireError(f"{kind} query needs a {kind} message")
    return msg


def _header(msg: Mapping, where: str) -> None:
    """The fields that say which run, cycle and planner replica an in-run message is for."""
    _run_id(msg, where)
    _get(msg, "cycle", _is_int, "an integer", where)
    _replica(msg, "planner", where)


def read_start(msg) -> Mapping:
    """The simulator's view of a start query: the run id to answer and the fields it judges
    (setting, scenario, replan_steps); their values are the simulator's to accept or reject."""
    _expect(msg, "start")
    _run_id(msg, "start")
    for name in ("setting", "scenario"):
        if name not in msg:
            raise wire.WireError(f"start.{name} is missing")
    return msg


def read_start_reply(msg: Mapping) -> Mapping:
    _get(msg, "accepted", _is_bool, "a boolean", "start_reply")
    if "busy" in msg:
        _get(msg, "busy", _is_bool, "a boolean", "start_reply")
    return msg


def read_scene(msg: Mapping) -> Mapping:
    """The planner's view: Gamma, the road bounds on its grid, the setting, the seed."""
    _run_id(msg, "scene")
    _text(msg, "setting", "scene")
    _array(msg, "reference", "scene", (None, 2))
    _array(msg, "road_left", "scene", (None,))
    _array(msg, "road_right", "scene", (None,))
    if "planner_seed" in msg:
        _get(msg, "planner_seed", lambda v: _is_int(v) and v >= 0, "a non-negative integer",
             "scene")
    if "planner_config" in msg:
        _get(msg, "planner_config", Mapping, "a map", "scene")
    return msg


def read_observation(msg: Mapping) -> Mapping:
    """The planner's view: the planning problem of this cycle."""
    _header(msg, "observation")
    _text(msg, "setting", "observation")
    _replica(msg, "simulator", "observation")
    _array(msg, "ego_frenet", "observation", (6,))
    _get(msg, "desired_speed", _is_number, "a number", "observation")
    if msg.get("max_proposal_speed") is not None:
        _get(msg, "max_proposal_speed", _is_number, "a number", "observation")
    if msg.get("action_domain") is not None:
        _array(msg, "action_domain", "observation", (2, 3))
    if msg.get("arrival") is not None:
        _array(msg, "arrival", "observation", (10,))
    if msg.get("fallback_domain") is not None:
        _array(msg, "fallback_domain", "observation", (2, 3))
    pred = _get(msg, "predictions", Mapping, "a map", "observation")
    _array(pred, "poses", "observation.predictions")
    _array(pred, "dims", "observation.predictions")
    return msg


def read_observation_features(msg: Mapping, shapes: Mapping[str, tuple]) -> Mapping:
    """The world model's view: the features `obs`, each of the shape it was trained on
    (shapes: key -> shape), so one misshapen observation never fails a whole batch."""
    _header(msg, "observation")
    _text(msg, "setting", "observation")
    _get(msg, "is_first", _is_bool, "a boolean", "observation")
    obs = _get(msg, "obs", Mapping, "a map", "observation")
    for key, shape in shapes.items():
        _array(obs, key, "observation.obs", tuple(shape))
    return msg


def read_goal(msg: Mapping) -> Mapping:
    _header(msg, "goal")
    _array(msg, "goal", "goal", (3,))
    if msg.get("agent_domain") is not None:
        _get(msg, "agent_domain", lambda v: v in AGENT_DOMAINS, f"one of {AGENT_DOMAINS}",
             "goal")
    return msg


def read_plan(msg: Mapping) -> Mapping:
    """The simulator's view: a trajectory of arrays and statistics when `ok`."""
    _header(msg, "plan")
    if _get(msg, "ok", _is_bool, "a boolean", "plan"):
        traj = _get(msg, "trajectory", Mapping, "a map", "plan")
        for key in traj:
            _array(traj, key, "plan.trajectory", (None,))
        _get(msg, "stats", Mapping, "a map", "plan")
    return msg


def read_candidates(msg: Mapping) -> Mapping:
    """A viewer's (the gateway's) view: the arrays agree in shape and the codes are classes."""
    _header(msg, "candidates")
    _array(msg, "origin", "candidates", (2,))
    xy = _array(msg, "xy", "candidates", (None, None, 2))
    classes = _array(msg, "classes", "candidates", (xy.shape[0],))
    _array(msg, "chosen", "candidates", (None, 2))
    if classes.size and (classes.min() < 0 or classes.max() >= len(CANDIDATE_CLASSES)):
        raise wire.WireError(f"candidates.classes must be codes 0-{len(CANDIDATE_CLASSES) - 1}"
                             " (core.outcomes.CANDIDATE_CLASSES)")
    if "proposal" in msg:
        _get(msg, "proposal", lambda v: _is_int(v) and 0 <= v < xy.shape[0],
             "an index into xy", "candidates")
    return msg


def candidate_metres(msg: Mapping, name: str = "xy") -> np.ndarray:
    """A candidates message's poses back in metres (absolute coordinates)."""
    unit = float(msg.get("unit_m", CANDIDATE_UNIT_M))
    return np.asarray(msg[name], float) * unit + np.asarray(msg["origin"], float)


def read_result(msg: Mapping) -> Mapping:
    """What the planner and the world model need of a result: which run's state to free."""
    _run_id(msg, "result")
    return msg


def read_results(msg: Mapping) -> Mapping:
    """The gateway's view of an outbox; each result body is stored (or logged) on its own."""
    _replica(msg, "simulator", "results")
    items = _get(msg, "results", list, "a list", "results")
    if not all(isinstance(b, Mapping) for b in items):
        raise wire.WireError("results.results must hold maps")
    for i, body in enumerate(items):
        _run_id(body, f"results.results[{i}]")
    held = msg.get("held", [])
    if not isinstance(held, list):
        raise wire.WireError(f"results.held must be a list, got {type(held).__name__}")
    for i, run_id in enumerate(held):
        check_run_id(run_id, f"results.held[{i}]")
    return msg


def read_ack(msg) -> list[str]:
    """The run ids a gateway acknowledges."""
    _expect(msg, "ack")
    ids = _get(msg, "run_ids", list, "a list", "ack")
    return [check_run_id(i, f"ack.run_ids[{n}]") for n, i in enumerate(ids)]
