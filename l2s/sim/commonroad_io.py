"""CommonRoad XML in and out (commonroad-io 2024.3).

Import: lanelets become lanes; dynamic obstacles' recorded trajectories are the ground-truth
predictions; Gamma comes from l2s's own lanelet routing (Dijkstra over successor and
same-direction neighbour edges, a lane change costs 20 m extra and is blended over the
lanelet where it happens), from the lanelet holding the ego's start to a goal lanelet, and is
continued along successors for up to 60 m past the goal so the 3 s horizon stays on the road.
The goal region is the goal shape (or goal lanelets) projected onto Gamma; its time window is
the planning problem's time-step interval. Only the first planning problem is used.

Every document is first parsed with defusedxml (DTDs, entity expansion and external entities
refused) before commonroad-io sees it. A file l2s cannot use raises ScenarioError naming the
file and the reason.

Export: a generated scenario as CommonRoad XML (lanes cut into 20 m lanelets, obstacles with
trajectory predictions, planning problem with a polygon goal and time window) and a driven
run as a CommonRoad solution file (KS model, BMW 320i).
"""
from __future__ import annotations

import contextlib
import heapq
import io
import os
import tempfile
import warnings

import defusedxml.ElementTree as SafeET
import numpy as np
from defusedxml import DefusedXmlException

from l2s.sim.scenario import (EgoStart, Goal, Lane, Obstacle, Scenario, ScenarioError,
                              gamma_path)

LANE_CHANGE_PENALTY = 20.0
EXTEND_PAST_GOAL = 60.0
EXPORT_PIECE = 20.0
DEFAULT_DESIRED_SPEED = 14.0
MAX_XML_BYTES = 50 * 1024 * 1024
MAX_TIME_LIMIT_S = 300.0   # per-step tables are sized by the goal window: bound the memory
STATIC_STEPS = 10000       # a static obstacle's poses: > MAX_TIME_LIMIT_S / dt + horizon


def check_xml_safe(data: bytes, name: str) -> None:
    """Refuse DTDs, entity declarations and external references; refuse broken XML."""
    if len(data) > MAX_XML_BYTES:
        raise ScenarioError(f"{name}: larger than {MAX_XML_BYTES // (1024 * 1024)} MB")
    try:
        root = SafeET.fromstring(data, forbid_dtd=True, forbid_entities=True,
                                 forbid_external=True)
    except DefusedXmlException as exc:
        raise ScenarioError(f"{name}: refused unsafe XML ({type(exc).__name__}: DTDs and "
                            "entities are not allowed)") from None
    except SafeET.ParseError as exc:
        raise ScenarioError(f"{name}: not well-formed XML ({exc})") from None
    if root.tag != "commonRoad":
        raise ScenarioError(f"{name}: not a CommonRoad document (root element <{root.tag}>)")


def load_commonroad(path: str) -> Scenario:
    with open(path, "rb") as fh:
        data = fh.read()
    return load_commonroad_bytes(data, os.path.basename(path))


def load_commonroad_bytes(data: bytes, name: str = "upload.xml") -> Scenario:
    check_xml_safe(data, name)
    from commonroad.common.file_reader import CommonRoadFileReader

    with tempfile.NamedTemporaryFile(suffix=".xml") as tmp:
        tmp.write(data)
        tmp.flush()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cr, pps = CommonRoadFileReader(tmp.name).open()
        except Exception as exc:  # commonroad-io raises many types on bad content
            detail = str(exc).replace(tmp.name, name)     # never show the server's temp path
            raise ScenarioError(f"{name}: commonroad-io cannot read it ({type(exc).__name__}: "
                                f"{detail})") from None
    if not pps.planning_problem_dict:
        raise ScenarioError(f"{name}: no planning problem")
    pp = pps.planning_problem_dict[sorted(pps.planning_problem_dict)[0]]
    try:
        return _from_commonroad(cr, pp, name)
    except ScenarioError:
        raise
    except Exception as exc:  # geometry of odd maps: report, never a traceback
        raise ScenarioError(f"{name}: cannot use it ({type(exc).__name__}: {exc})") from None


def _lanes(net) -> dict[int, Lane]:
    lanes = {}
    for ll in net.lanelets:
        lanes[ll.lanelet_id] = Lane(
            id=ll.lanelet_id, center=np.asarray(ll.center_vertices, float),
            left=np.asarray(ll.left_vertices, float), right=np.asarray(ll.right_vertices, float),
            successors=tuple(ll.successor),
            left_neighbour=ll.adj_left if ll.adj_left_same_direction else None,
            right_neighbour=ll.adj_right if ll.adj_right_same_direction else None)
    return lanes


def _length(poly: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(poly, axis=0).T))) if len(poly) > 1 else 0.0


def route(lanes: dict[int, Lane], start: list[int], goals: set[int]) -> list[tuple[int, str]]:
    """Cheapest lanelet sequence [(id, how)] from any start to any goal lanelet (Dijkstra);
    `how` is 'start', 'follow' (a successor) or 'change' (a same-direction neighbour)."""
    pq = [(0.0, s) for s in start if s in lanes]
    heapq.heapify(pq)
    cost = {s: 0.0 for _, s in pq}
    prev: dict[int, tuple[int, str] | None] = {s: None for _, s in pq}
    done: set[int] = set()
    while pq:
        c, node = heapq.heappop(pq)
        if node in done:
            continue
        done.add(node)
        if node in goals:
            out, cur = [], node
            while cur is not None:
                p = prev[cur]
                out.append((cur, p[1] if p else "start"))
                cur = p[0] if p else None
            return out[::-1]
        ln = lanes[node]
        length = _length(ln.center)
        edges = [(s, "follow", length) for s in ln.successors if s in lanes]
        edges += [(n, "change", 0.5 * length + LANE_CHANGE_PENALTY)
                  for n in (ln.left_neighbour, ln.right_neighbour) if n in lanes]
        for nxt, how, w in edges:
            if nxt not in done and c + w < cost.get(nxt, np.inf):
                cost[nxt] = c + w
                prev[nxt] = (node, how)
                heapq.heappush(pq, (c + w, nxt))
    return []


def _resample(poly: np.ndarray, n: int) -> np.ndarray:
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])
    u = np.linspace(0.0, cum[-1], n)
    return np.column_stack([np.interp(u, cum, poly[:, 0]), np.interp(u, cum, poly[:, 1])])


def route_polyline(lanes: dict[int, Lane], seq: list[tuple[int, str]]) -> np.ndarray:
    """Centrelines along the route; a lane change blends the two neighbours' centrelines
    with a smooth weight over the lanelet where it happens."""
    pts: list[np.ndarray] = []
    for k, (lid, how) in enumerate(seq):
        c = lanes[lid].center
        if how == "change" and k > 0:
            prev = lanes[seq[k - 1][0]].center
            n = max(len(c), len(prev), 20)
            a, b = _resample(prev, n), _resample(c, n)
            u = np.linspace(0, 1, n)[:, None]
            w = u ** 3 * (10 - 15 * u + 6 * u * u)
            blended = (1 - w) * a + w * b
            # the previous lanelet's own centreline was already added: replace it
            if pts:
                pts.pop()
            pts.append(blended)
        else:
            pts.append(c)
    out = np.vstack(pts)
    keep = np.concatenate([[True], np.hypot(*np.diff(out, axis=0).T) > 1e-6])
    return out[keep]


def _extend(lanes: dict[int, Lane], last: int, metres: float) -> list[np.ndarray]:
    out, cur, got = [], last, 0.0
    while got < metres and lanes[cur].successors:
        nxt = next((s for s in lanes[cur].successors if s in lanes), None)
        if nxt is None:
            break
        out.append(lanes[nxt].center)
        got += _length(lanes[nxt].center)
        cur = nxt
    return out


def _from_commonroad(cr, pp, name: str) -> Scenario:
    """The Scenario of a CommonRoad scenario and its planning problem, built once Gamma and
    the goal region on it are known."""
    lanes = _lanes(cr.lanelet_network)
    if not lanes:
        raise ScenarioError(f"{name}: no lanelets")
    init = pp.initial_state
    pos = np.asarray(init.position, float)
    start = cr.lanelet_network.find_lanelet_by_position([pos])[0]
    if not start:
        raise ScenarioError(f"{name}: the ego's start {pos.round(2).tolist()} is on no lanelet")
    gstate = pp.goal.state_list[0]
    goal_ids, goal_shape = _goal_lanelets(cr, pp, gstate, name)
    seq = route(lanes, list(start), goal_ids)
    if not seq:
        raise ScenarioError(f"{name}: no route from lanelet(s) {sorted(start)} to the goal "
                            f"lanelet(s) {sorted(goal_ids)}")
    poly = np.vstack([route_polyline(lanes, seq), *_extend(lanes, seq[-1][0], EXTEND_PAST_GOAL)])
    dt = _time_step(cr, name)
    t_lo, t_hi = _time_window(gstate, dt, name)
    ego = _ego_start(init, pos, name)
    obstacles = [_obstacle(o, dt) for o in list(cr.dynamic_obstacles) + list(cr.static_obstacles)]
    path = gamma_path(name, poly)
    goal = _goal_region(path, lanes, goal_ids, goal_shape, t_lo, t_hi, name)
    sc = Scenario(
        name=str(cr.scenario_id), lanes=list(lanes.values()), reference=poly,
        obstacles=obstacles, ego=ego, goal=goal, time_limit=t_hi, dt=dt,
        desired_speed=_desired_speed(gstate),
        meta={"source": "commonroad", "file": name, "route": [lid for lid, _ in seq],
              "goal_lanelets": sorted(goal_ids),
              "planning_problem_id": int(pp.planning_problem_id)},
        path=path)
    try:
        return sc.prepare()        # the drivable bounds and the tables: fail here, not later
    except ValueError as exc:
        raise ScenarioError(f"{name}: {exc}") from None


def _goal_lanelets(cr, pp, gstate, name: str) -> tuple[set[int], object]:
    """The goal lanelets (given, else the lanelet under the goal shape's centre) and the
    goal shape (None when the goal names only lanelets)."""
    goal_ids: set[int] = set()
    for ids in (pp.goal.lanelets_of_goal_position or {}).values():
        goal_ids.update(ids)
    goal_shape = getattr(gstate, "position", None)
    if not goal_ids and goal_shape is not None:
        centre = np.asarray(goal_shape.center if hasattr(goal_shape, "center")
                            else goal_shape.shapes[0].center, float)
        goal_ids.update(cr.lanelet_network.find_lanelet_by_position([centre])[0])
    if not goal_ids:
        raise ScenarioError(f"{name}: the goal region lies on no lanelet")
    return goal_ids, goal_shape


def _time_step(cr, name: str) -> float:
    dt = float(cr.dt)
    sim_dt = Scenario.dt
    if not np.isfinite(dt) or abs(dt - sim_dt) > 1e-9:
        raise ScenarioError(f"{name}: timeStepSize is {dt}; l2s plans and simulates in "
                            f"{sim_dt} s steps (resample the scenario to {sim_dt} s)")
    return dt


def _time_window(gstate, dt: float, name: str) -> tuple[float, float]:
    """The goal's time window in seconds (the planning problem's time-step interval)."""
    t_iv = getattr(gstate, "time_step", None)
    t_lo = float(t_iv.start) * dt if t_iv is not None else 0.0
    t_hi = float(t_iv.end) * dt if t_iv is not None else 30.0
    if not (0.0 <= t_lo <= t_hi):
        raise ScenarioError(f"{name}: goal time window [{t_lo:g}, {t_hi:g}] s is empty or "
                            "negative")
    if t_hi > MAX_TIME_LIMIT_S:
        raise ScenarioError(f"{name}: goal time window ends at {t_hi:g} s; l2s runs scenarios "
                            f"of at most {MAX_TIME_LIMIT_S:g} s")
    return t_lo, t_hi


def _ego_start(init, pos: np.ndarray, name: str) -> EgoStart:
    v0 = float(getattr(init, "velocity", 0.0) or 0.0)
    if not np.isfinite(v0) or v0 < 0.0:
        raise ScenarioError(f"{name}: initial state velocity is {v0}; it must be >= 0 "
                            "(l2s does not reverse)")
    return EgoStart(x=float(pos[0]), y=float(pos[1]), psi=float(init.orientation), v=v0,
                    a=float(getattr(init, "acceleration", 0.0) or 0.0))


def _desired_speed(gstate) -> float:
    """The middle of the goal's velocity interval, else DEFAULT_DESIRED_SPEED; at most 15."""
    v_iv = getattr(gstate, "velocity", None)
    v_des = (0.5 * (v_iv.start + v_iv.end) if v_iv is not None and hasattr(v_iv, "start")
             else DEFAULT_DESIRED_SPEED)
    return float(min(v_des, 15.0))


def _goal_region(path, lanes: dict[int, Lane], goal_ids: set[int], goal_shape, t_lo: float,
                 t_hi: float, name: str) -> Goal:
    """The goal region on Gamma: the goal shape's (or goal lanelets') vertices projected."""
    if goal_shape is not None and hasattr(goal_shape, "shapely_object"):
        geom = goal_shape.shapely_object
        verts = np.asarray(geom.exterior.coords if hasattr(geom, "exterior")
                           else np.vstack([np.asarray(g.exterior.coords) for g in geom.geoms]))
    else:
        verts = np.vstack([np.vstack([lanes[g].left, lanes[g].right]) for g in goal_ids
                           if g in lanes])
    s_v, d_v = path.to_curvilinear(verts[:, 0], verts[:, 1])
    ok = np.abs(d_v) < 10.0
    if not ok.any():
        raise ScenarioError(f"{name}: the goal region is not near the route")
    return Goal(float(s_v[ok].min()), float(s_v[ok].max()), float(min(d_v[ok].min(), -0.5)),
                float(max(d_v[ok].max(), 0.5)), t_lo, t_hi)


def _obstacle(o, dt: float) -> Obstacle:
    shape = o.obstacle_shape
    if hasattr(shape, "length"):
        length, width = float(shape.length), float(shape.width)
    elif hasattr(shape, "radius"):
        length = width = 2.0 * float(shape.radius)
    else:
        v = np.asarray(shape.vertices)
        length, width = float(np.ptp(v[:, 0])), float(np.ptp(v[:, 1]))
    states = [o.initial_state]
    pred = getattr(o, "prediction", None)
    if pred is not None and hasattr(pred, "trajectory"):
        states += list(pred.trajectory.state_list)
    poses = np.array([[*np.asarray(st.position, float), float(getattr(st, "orientation", 0.0))]
                      for st in states])
    speed = np.array([float(getattr(st, "velocity", 0.0) or 0.0) for st in states])
    first = int(o.initial_state.time_step)
    if pred is None:   # static: present for the whole scenario (filled by prepare's window)
        poses = np.repeat(poses, STATIC_STEPS, axis=0)
        speed = np.zeros(STATIC_STEPS)
    return Obstacle(id=int(o.obstacle_id), length=length, width=width, poses=poses, speed=speed,
                    first_step=first, kind=str(o.obstacle_type.value))


# ---------------------------------------------------------------------------- export
def export_commonroad(sc: Scenario, path: str) -> None:
    """Write a generated scenario as CommonRoad XML."""
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Polygon as CRPolygon, Rectangle
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType, StaticObstacle
    from commonroad.scenario.scenario import Scenario as CRScenario, ScenarioID
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    sc.prepare()
    meta = sc.meta
    sid = ScenarioID(country_id="ZAM", map_name=f"L2s{str(meta.get('suite', 'x')).capitalize()}",
                     map_id=int(meta.get("seed", 0)) + 1,
                     configuration_id=int(meta.get("index", 0)) + 1,
                     obstacle_behavior="T", prediction_id=1)
    cr = CRScenario(dt=sc.dt, scenario_id=sid)
    lanelets = _export_lanelets(sc.lanes, Lanelet)
    cr.add_objects(LaneletNetwork.create_from_lanelet_list(lanelets))
    for ob in sc.obstacles:
        shape = Rectangle(ob.length, ob.width)
        p0 = ob.poses[0]
        init = InitialState(time_step=ob.first_step, position=p0[:2].copy(), orientation=float(p0[2]),
                            velocity=float(ob.speed[0]), acceleration=0.0, yaw_rate=0.0,
                            slip_angle=0.0)
        if ob.kind == "static":
            cr.add_objects(StaticObstacle(ob.id, ObstacleType.PARKED_VEHICLE, shape, init))
            continue
        n = min(ob.poses.shape[0], sc.steps + 1)
        states = [CustomState(time_step=ob.first_step + k, position=ob.poses[k, :2].copy(),
                              orientation=float(ob.poses[k, 2]), velocity=float(ob.speed[k]))
                  for k in range(1, n)]
        pred = TrajectoryPrediction(Trajectory(ob.first_step + 1, states), shape)
        cr.add_objects(DynamicObstacle(ob.id, ObstacleType.CAR, shape, init, pred))
    g = sc.goal
    s = np.linspace(g.s_lo, g.s_hi, 12)
    left = np.column_stack(sc.path.to_cartesian(s, np.full_like(s, g.d_hi)))
    right = np.column_stack(sc.path.to_cartesian(s, np.full_like(s, g.d_lo)))
    goal_poly = CRPolygon(np.vstack([right, left[::-1]]))
    steps = (int(round(g.t_lo / sc.dt)), int(round(g.t_hi / sc.dt)))
    goal = GoalRegion([CustomState(position=goal_poly, time_step=Interval(*steps))])
    e = sc.ego
    init = InitialState(time_step=0, position=np.array([e.x, e.y]), orientation=e.psi,
                        velocity=e.v, acceleration=e.a, yaw_rate=0.0, slip_angle=0.0)
    pps = PlanningProblemSet([PlanningProblem(1, init, goal)])
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")   # the writer prints about the default location
        CommonRoadFileWriter(cr, pps, author="l2s", affiliation="l2s",
                             source=f"l2s generator {sc.name}", tags=set()).write_to_file(
            path, OverwriteExistingFile.ALWAYS)


def _export_lanelets(lanes: list[Lane], Lanelet) -> list:
    """Cut each lane into EXPORT_PIECE m lanelets with successor and neighbour links."""
    pieces: dict[int, list[int]] = {}
    out = []
    cut = {}
    for lane in lanes:
        n = max(int(np.ceil(_length(lane.center) / EXPORT_PIECE)), 1)
        m = max(len(lane.center), 2)
        c, lft, rgt = (_resample(p, (m - 1) // n * n + 1) for p in (lane.center, lane.left, lane.right))
        step = (c.shape[0] - 1) // n
        cut[lane.id] = [(c[i * step:(i + 1) * step + 1], lft[i * step:(i + 1) * step + 1],
                         rgt[i * step:(i + 1) * step + 1]) for i in range(n)]
        pieces[lane.id] = [lane.id * 1000 + i + 1 for i in range(n)]
    for lane in lanes:
        ids = pieces[lane.id]
        for i, (c, lft, rgt) in enumerate(cut[lane.id]):
            left_n = pieces.get(lane.left_neighbour, [None] * len(ids))
            right_n = pieces.get(lane.right_neighbour, [None] * len(ids))
            out.append(Lanelet(
                left_vertices=lft, center_vertices=c, right_vertices=rgt, lanelet_id=ids[i],
                predecessor=[ids[i - 1]] if i else [], successor=[ids[i + 1]] if i + 1 < len(ids) else [],
                adjacent_left=left_n[i] if i < len(left_n) else None,
                adjacent_left_same_direction=True if lane.left_neighbour in pieces else None,
                adjacent_right=right_n[i] if i < len(right_n) else None,
                adjacent_right_same_direction=True if lane.right_neighbour in pieces else None))
    return out


def export_solution(episode, path: str) -> str:
    """Moved to `l2s.sim.commonroad_solution` (the executed KS states); kept for old callers."""
    from l2s.sim.commonroad_solution import export_solution as export

    return export(episode, path)
