"""The l2s Scenario of one CommonRoad planning problem.

Lanelets become lanes; obstacles are CommonRoad's own occupancies (commonroad_obstacles.py);
Gamma follows commonroad-route-planner's lanelet route (commonroad_route.py) to a goal state
(commonroad_goal.py); the desired speed follows the goal (speed_rule.py). Time: episode step
k is CommonRoad time step t0 + k, t0 = the planning problem's initial time step; the time
limit is the latest goal window's end minus t0. Route choice: the routes to the positioned
goal states' lanelets, fewest lane changes first, then those ending on a preferred goal
lanelet (commonroad_goal.py), then shortest; the first whose Gamma runs
through a goal state ahead of the ego gives the target (the goal state Gamma enters first).
Without such a route, a time-only goal state is planned on the survival route. A planning
problem is refused (ScenarioError naming the CommonRoad feature) only where no goal state
can be reached driving forward on the lanelets, or where l2s lacks what the file needs.
"""
from __future__ import annotations

import numpy as np

from l2s.core.geometry import RoadBounds
from l2s.sim import commonroad_goal as crgoal
from l2s.sim import commonroad_route as crroute
from l2s.sim.commonroad_line import smoothest_line
from l2s.sim.commonroad_obstacles import check_finite, obstacles_of
from l2s.sim.scenario import (CommonRoadSource, EgoStart, Lane, Scenario, ScenarioError,
                              drivable_bounds, gamma_path)
from l2s.sim.speed_rule import DEFAULT_CRUISE, SpeedRule

MAX_TIME_LIMIT_S = 300.0   # per-step tables are sized by the goal window: bound the memory
MAX_ROUTES = 8             # candidate routes tried per planning problem
SLIVER_M = 0.05            # hairline gaps between neighbouring lanelets closed up to 2x this
BOUNDS_SPACING_M = 0.25    # drivable bounds cut this often: a map may begin just behind the ego


def lanes_of(net) -> list[Lane]:
    return [Lane(id=ll.lanelet_id, center=np.asarray(ll.center_vertices, float),
                 left=np.asarray(ll.left_vertices, float),
                 right=np.asarray(ll.right_vertices, float),
                 successors=tuple(ll.successor),
                 left_neighbour=ll.adj_left if ll.adj_left_same_direction else None,
                 right_neighbour=ll.adj_right if ll.adj_right_same_direction else None)
            for ll in net.lanelets]


def road_area(lanes: list[Lane]):
    """The union of the lanelet polygons with hairline gaps closed: neighbouring lanelets of
    real maps share an edge only up to rounding, and a gap of a millimetre would cut the
    drivable bounds across Gamma at the lane boundary (a lane change would leave the road).
    A morphological closing by SLIVER_M (mitred) keeps the outer edges where they are."""
    from shapely.ops import unary_union

    area = unary_union([ln.polygon() for ln in lanes])
    return area.buffer(SLIVER_M, join_style="mitre").buffer(-SLIVER_M, join_style="mitre")


def judged_road(area, cr):
    """`area` less CommonRoad's own road boundary: the triangles its solution checker builds
    (`commonroad_dc.boundary.construction`, 'section_triangles' and 'triangulation'), which
    the judge checks every step against. The lanelet union alone is wider: two lanelets
    that share a border without being adjacent (DEU_A9-1's on-ramp beside the carriageway,
    until they merge) are drivable side by side in the union, but their shared border is a
    boundary for CommonRoad, and a plan that changed lanes across it was judged off the
    road. The planner's bounds then end where the judge's road ends."""
    import warnings

    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from commonroad_dc.boundary import construction
        boundary = construction.construct(cr, ["section_triangles", "triangulation"])
    walls = unary_union([Polygon(np.array(t.vertices()))
                         for t in boundary["triangulation"].unpack()])
    return area.difference(walls)


def speed_limits(net) -> dict[int, float]:
    """Each lanelet's lowest MAX_SPEED sign (m/s), for lanelets that reference one."""
    signs = {}
    for ts in net.traffic_signs:
        for el in ts.traffic_sign_elements:
            if getattr(el.traffic_sign_element_id, "name", "") == "MAX_SPEED":
                try:
                    v = float(el.additional_values[0])
                except (IndexError, TypeError, ValueError):
                    continue
                if np.isfinite(v) and v > 0:
                    signs[ts.traffic_sign_id] = min(v, signs.get(ts.traffic_sign_id, np.inf))
    out = {}
    for ll in net.lanelets:
        vals = [signs[t] for t in (ll.traffic_signs or ()) if t in signs]
        if vals:
            out[int(ll.lanelet_id)] = float(min(vals))
    return out


def _limit_rows(path, net, ids: list[int], limits: dict[int, float]):
    """(s_from, s_to, v_max) along Gamma for the route lanelets that are signed."""
    rows = []
    for lid in dict.fromkeys(ids):
        if lid not in limits:
            continue
        c = np.asarray(net.find_lanelet_by_id(lid).center_vertices, float)
        s, d = path.to_curvilinear(c[[0, -1], 0], c[[0, -1], 1])
        if np.all(np.abs(d) < 5.0):
            rows.append((float(min(s)), float(max(s)), limits[lid]))
    return tuple(rows)


def _time_step(cr, name: str) -> float:
    dt = float(cr.dt)
    if not np.isfinite(dt) or abs(dt - Scenario.dt) > 1e-9:
        raise ScenarioError(f"{name}: timeStepSize is {dt}; l2s plans and simulates in "
                            f"{Scenario.dt} s steps (resample the scenario to {Scenario.dt} s)")
    return dt


def _ego_start(init, name: str) -> EgoStart:
    v0 = float(getattr(init, "velocity", 0.0) or 0.0)
    if not np.isfinite(v0) or v0 < 0.0:
        raise ScenarioError(f"{name}: initial state velocity is {v0}; it must be >= 0 "
                            "(l2s does not reverse)")
    pos = np.asarray(init.position, float)
    return EgoStart(x=float(pos[0]), y=float(pos[1]), psi=float(init.orientation), v=v0,
                    a=float(getattr(init, "acceleration", 0.0) or 0.0))


def _candidate_routes(net, pp, live: list[crgoal.GoalState], name: str, pid: int):
    """[(lanelet ids, survival?)]: routes to positioned goal states, then survival."""
    goal_ids = set().union(*[g.lanelets for g in live if g.positioned]) if live else set()
    routes, why = [], []
    if goal_ids:
        try:
            found = crroute.plan_lanelet_routes(net, pp, goal_ids)
            preferred = set().union(*[g.preferred for g in live if g.positioned])
            found.sort(key=lambda ids: (crroute.lane_changes(net, ids),
                                        ids[-1] not in preferred,
                                        crroute.route_length(net, ids)))
            routes += [(ids, False) for ids in found]
        except crroute.RouteError as exc:
            why.append(str(exc))
    if any(not g.positioned for g in live):
        try:
            routes += [(ids, True) for ids in crroute.plan_lanelet_routes(net, pp, set())]
        except crroute.RouteError as exc:
            why.append(str(exc))
    if not routes:
        unplaced = [g for g in live if g.positioned and not g.lanelets]
        if unplaced and len(unplaced) == len(live):
            raise ScenarioError(f"{name}: planning problem {pid}: the position of "
                                f"{crgoal.describe(unplaced[0])} lies on no lanelet")
        raise ScenarioError(f"{name}: planning problem {pid}: no route "
                            f"({'; '.join(dict.fromkeys(why))})")
    return routes[:MAX_ROUTES]


def _gamma(net, lanes: list[Lane], ids: list[int], ego: EgoStart, live, survival: bool,
           name: str):
    """(ids, path, route end s, extension ids, polyline) for one lanelet route (`lanes`: the
    network's, `lanes_of`)."""
    ids = crroute.drop_opposite_start(net, ids, ego.psi, (ego.x, ego.y))
    ends_here = [g for g in live if g.positioned and ids[-1] in g.lanelets]
    geometry = None
    if ends_here:
        from shapely.ops import unary_union
        geometry = unary_union([g.geometry for g in ends_here])
    poly = crroute.route_polyline(net, ids, (ego.x, ego.y), geometry, ego.v)
    ext = [] if survival else crroute.extension(net, ids[-1])
    full = np.vstack([poly, crroute.centrelines(net, ext)]) if ext else poly
    route = set(ids) | set(ext)
    full = smoothest_line(full, road_area([ln for ln in lanes if ln.id in route]),
                          (ego.x, ego.y))
    path = gamma_path(name, full)
    s_end = float(path.to_curvilinear(poly[-1:, 0], poly[-1:, 1])[0][0])
    return ids, path, s_end, ext, full


def _unreached(g: crgoal.GoalState, verdict: str, ids: list[int]) -> str:
    """Why goal state `g` gives no target on the route `ids` (a refusal's words)."""
    if verdict == "behind":
        return (f"{crgoal.describe(g)} lies behind the initial state on its lanelet (l2s "
                "drives forward only)")
    if verdict == "opposed":
        lo, hi = g.orientation
        return (f"{crgoal.describe(g)} asks for an orientation in [{lo:.3f}, {hi:.3f}] rad, "
                f"more than 90 degrees from the heading of every route through its position "
                f"(l2s drives forward only)")
    return f"{crgoal.describe(g)} lies off the route {ids} l2s drives"


def open_behind(path, road: RoadBounds, s_from: float) -> RoadBounds:
    """The drivable bounds with every cross-section behind `s_from` (the ego's centre at the
    start) at least as wide as the one at `s_from`. l2s never reverses, so the rear corners
    only sweep space the car occupies at the start, which CommonRoad's initial state puts on
    the road; without this, a car whose rear stands within the planning margin of the mapped
    road's first metre (the RUS_Bicycle starts, 1 m from a lanelet with no predecessor) has
    every candidate's rear corners off the road at once. The bounds only shape the plan; the
    verdict is CommonRoad's own road boundary."""
    left, right = road.at(path, np.array([s_from]))
    behind = path.s < s_from
    return RoadBounds(np.where(behind, np.maximum(road.d_left, left[0]), road.d_left),
                      np.where(behind, np.minimum(road.d_right, right[0]), road.d_right))


def build_scenario(cr, pps, pid: int, name: str, tables: bool = True) -> Scenario:
    """The Scenario of planning problem `pid` of the CommonRoad scenario `cr` (`tables`:
    see Scenario.prepare)."""
    pp = pps.planning_problem_dict[pid]
    net = cr.lanelet_network
    dt = _time_step(cr, name)
    lanes = lanes_of(net)
    if not lanes:
        raise ScenarioError(f"{name}: no lanelets")
    for ln in lanes:
        for side in ("center", "left", "right"):
            check_finite(f"{name}: lanelet {ln.id} {side} vertices", getattr(ln, side), ("x", "y"))
    t0 = int(pp.initial_state.time_step)
    ego = _ego_start(pp.initial_state, name)
    check_finite(f"{name}: planning problem {pid} initial state",
                 [ego.x, ego.y, ego.psi, ego.v, ego.a],
                 ("x", "y", "orientation", "velocity", "acceleration"))
    try:
        obstacles = obstacles_of(cr, t0)       # checked here, before any geometry uses them
    except ScenarioError as exc:
        raise ScenarioError(f"{name}: {exc}") from None
    states = crgoal.goal_states(pp, net)
    live = [g for g in states if g.steps[1] > t0]
    if not live:
        raise ScenarioError(f"{name}: planning problem {pid}: every goal state's time window "
                            f"ends at or before the initial time step {t0}")
    time_limit = max(g.steps[1] - t0 for g in live) * dt
    if time_limit > MAX_TIME_LIMIT_S:
        raise ScenarioError(f"{name}: goal time window ends at {time_limit:g} s after the "
                            f"initial state; l2s runs scenarios of at most "
                            f"{MAX_TIME_LIMIT_S:g} s")
    problems: list[str] = []
    chosen = None
    for ids, survival in _candidate_routes(net, pp, live, name, pid):
        ids, path, s_end, ext, poly = _gamma(net, lanes, ids, ego, live, survival, name)
        s_ego = float(path.to_curvilinear(np.array([ego.x]), np.array([ego.y]))[0][0])
        found = []
        for g in live:
            if g.positioned == survival:
                continue
            verdict, goal = crgoal.target_goal(path, g, s_ego, t0, dt, s_end)
            if goal is not None:
                found.append((goal.s_lo, goal.t_lo, g.index, g, goal))
            else:
                problems.append(_unreached(g, verdict, ids))
        if found:
            chosen = (ids, path, ext, poly, min(found, key=lambda f: f[:3]))
            break
    if chosen is None:
        raise ScenarioError(f"{name}: planning problem {pid}: "
                            + "; ".join(dict.fromkeys(problems or ["no goal state on a route"])))
    ids, path, ext, poly, (_, _, _, target, goal) = chosen
    rule = _speed_rule(net, path, ids + ext, ego, target)
    s_ego = float(path.to_curvilinear(np.array([ego.x]), np.array([ego.y]))[0][0])
    sc = Scenario(
        name=str(cr.scenario_id), lanes=lanes, reference=poly,
        obstacles=obstacles, ego=ego, goal=goal, time_limit=time_limit, dt=dt,
        desired_speed=rule.cruise_at(s_ego), speed_rule=rule,
        meta={"source": "commonroad", "file": name, "route": ids,
              "goal_lanelets": sorted(target.lanelets), "goal_state": target.index,
              "goal_kind": target.kind, "planning_problem_id": int(pid),
              "planning_problems": sorted(int(k) for k in pps.planning_problem_dict),
              "initial_time_step": t0, "lane_changes": crroute.lane_changes(net, ids)},
        commonroad=CommonRoadSource(cr, pps, int(pid), t0), path=path,
        road=open_behind(path, drivable_bounds(path, [judged_road(road_area(lanes), cr)],
                                               spacing=BOUNDS_SPACING_M), s_ego))
    try:
        return sc.prepare(tables=tables)   # the drivable bounds and the tables: fail here, not later
    except ValueError as exc:
        raise ScenarioError(f"{name}: {exc}") from None


def _speed_rule(net, path, ids: list[int], ego: EgoStart, target: crgoal.GoalState
                ) -> SpeedRule:
    cruise = max(ego.v, DEFAULT_CRUISE)
    velocity = target.velocity
    if velocity is not None and not target.positioned:
        # time (and velocity) only: hold a speed inside the interval the whole way
        lo, hi = velocity
        margin = min(0.5, 0.25 * (hi - lo))
        cruise, velocity = float(np.clip(cruise, lo + margin, hi - margin)), None
    return SpeedRule(cruise=cruise, limits=_limit_rows(path, net, ids, speed_limits(net)),
                     goal_velocity=velocity, positioned=target.positioned,
                     goal_orientation=target.orientation if target.positioned else None)
