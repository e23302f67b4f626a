"""Routing on a CommonRoad lanelet network: which lanelets (commonroad-route-planner), and
Gamma's polyline through them (l2s's own blend).

Which lanelets: commonroad-route-planner's `RoutePlanner` (networkx shortest paths over
successor edges and lane changes to same-direction neighbours; with no goal lanelet its
"survival" route: first successor, else the right, else the left neighbour, to the end of the
network). l2s hands it exactly the goal lanelets it chose (see commonroad_goal.py) through a
position-free copy of the planning problem, so the planner's own guess (the lanelet under the
goal shape's centre, which may be an overlapping lanelet or none) does not enter; its
duplicate routes are dropped; an unreachable goal is its ValueError.

Gamma's polyline is l2s's own, not the route planner's reference path, for three measured
reasons: its lane change is one quintic over the lanelet section where the change happens
(20 m in l2s's exported scenarios, whose lanes are cut into 20 m lanelets: a 3.5 m shift
over 20 m), l2s instead blends over up to LANE_CHANGE_M of parallel lanelets, starting no
earlier than the ego and ending where the goal begins if it lies in the target lane; the
reference path reads `goal.state_list[0].position`, so a planning problem whose first goal
state has no position fails when the route changes lanes; and it costs 15-230 ms per
candidate route (US101 maps) against ~1 ms here. The route starts KEEP_BEHIND_M behind the
ego on its lanelet (where the lanelet is that long) and is continued EXTEND_PAST_GOAL m along
successors past the goal so the planner's horizon stays on the road.
"""
from __future__ import annotations

import logging

import numpy as np
from shapely.geometry import LineString, Point

from l2s.core.geometry import (arc_lengths, drop_repeated_points, polyline_length,
                               resample_polyline)

LANE_CHANGE_M = 50.0       # a lane-change blend reaches back this far over parallel lanelets,
LANE_CHANGE_S = 4.0        # or this many seconds at the ego's start speed if longer
MIN_CHANGE_M = 15.0        # a shorter blend is stretched to this where the lanes allow,
MIN_CHANGE_S = 2.5         # or to this many seconds at the start speed if longer
EXTEND_PAST_GOAL = 60.0
KEEP_BEHIND_M = 30.0       # Gamma keeps this much of the real lane behind the ego


class RouteError(ValueError):
    """No lanelet route (the message says why in CommonRoad's terms)."""


def plan_lanelet_routes(net, pp, goal_lanelets: set[int]) -> list[list[int]]:
    """commonroad-route-planner's routes from the ego's lanelet(s) to any of
    `goal_lanelets` (empty: its survival route), duplicates removed."""
    from commonroad.common.util import Interval
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem
    from commonroad.scenario.state import CustomState
    from commonroad_route_planner.route_planner import RoutePlanner

    goal = GoalRegion([CustomState(time_step=Interval(0, 0))],
                      {0: sorted(goal_lanelets)} if goal_lanelets else None)
    proxy = PlanningProblem(pp.planning_problem_id, pp.initial_state, goal)
    try:
        planner = RoutePlanner(lanelet_network=net, planning_problem=proxy,
                               logging_level=logging.CRITICAL)
        routes = planner.plan_routes()
    except ValueError as exc:
        if "initial lanelet" in str(exc):
            raise RouteError("the initial state's position lies on no lanelet") from None
        raise RouteError(f"commonroad-route-planner finds no route to the goal lanelet(s) "
                         f"{sorted(goal_lanelets)}") from None
    out: list[list[int]] = []
    for r in routes:
        ids = [int(i) for i in r.lanelet_ids]
        if ids and ids not in out:
            out.append(ids)
    if not out:
        raise RouteError("commonroad-route-planner returned only empty routes")
    return out


def relations(net, ids: list[int]) -> list[str]:
    """'start', then 'follow' (successor) or 'change' (lateral neighbour) per lanelet."""
    out = ["start"]
    for a, b in zip(ids, ids[1:]):
        la = net.find_lanelet_by_id(a)
        if b in la.successor:
            out.append("follow")
        elif b in (la.adj_left, la.adj_right):
            out.append("change")
        else:
            raise RouteError(f"route steps from lanelet {a} to {b}, which is neither its "
                             "successor nor its neighbour")
    return out


def lane_changes(net, ids: list[int]) -> int:
    return sum(r == "change" for r in relations(net, ids))


def drop_opposite_start(net, ids: list[int], heading: float, xy) -> list[int]:
    """The route planner starts an ego driving against its lanelet on that lanelet and
    changes to the opposite neighbour (an overtake start); Gamma starts on the neighbour."""
    while len(ids) > 1:
        la = net.find_lanelet_by_id(ids[0])
        c = np.asarray(la.center_vertices, float)
        k = int(np.argmin(np.hypot(*(c - np.asarray(xy, float)).T)))
        k = min(k, len(c) - 2)
        lane_psi = np.arctan2(*(c[k + 1] - c[k])[::-1])
        off = abs(np.arctan2(np.sin(heading - lane_psi), np.cos(heading - lane_psi)))
        if off > 0.5 * np.pi and ids[1] in (la.adj_left, la.adj_right):
            ids = ids[1:]
        else:
            break
    return ids


def route_length(net, ids: list[int]) -> float:
    """Driven length: a lanelet left sideways for its neighbour is not driven twice."""
    rel = relations(net, ids) + ["follow"]
    return sum(polyline_length(np.asarray(net.find_lanelet_by_id(i).center_vertices, float))
               for i, nxt in zip(ids, rel[1:]) if nxt != "change")


def _steps(net, group: list[int]) -> list[str]:
    """The lateral steps of a lane-change group: 'left' / 'right' per change."""
    out = []
    for a, b in zip(group, group[1:]):
        out.append("left" if net.find_lanelet_by_id(a).adj_left == b else "right")
    return out


def _counterpart(net, lid: int, steps: list[str]) -> int | None:
    """The lanelet `steps` to the side of `lid` (same direction all the way), or None."""
    cur = net.find_lanelet_by_id(lid)
    for step in steps:
        nxt = cur.adj_left if step == "left" else cur.adj_right
        same = cur.adj_left_same_direction if step == "left" else cur.adj_right_same_direction
        if nxt is None or not same:
            return None
        cur = net.find_lanelet_by_id(nxt)
    return int(cur.lanelet_id)


def _chain(net, ids: list[int]) -> np.ndarray:
    pts = np.vstack([np.asarray(net.find_lanelet_by_id(i).center_vertices, float)
                     for i in ids])
    return drop_repeated_points(pts)


def _blend(source: np.ndarray, target: np.ndarray, u0: float, u1: float) -> np.ndarray:
    """Source to target with a quintic smoothstep between arc fractions u0 and u1."""
    n = max(int(np.ceil(max(polyline_length(source), polyline_length(target)) / 0.5)) + 1, 20)
    a, b = resample_polyline(source, n), resample_polyline(target, n)
    u = np.linspace(0.0, 1.0, n)
    x = np.clip((u - u0) / max(u1 - u0, 1e-9), 0.0, 1.0)[:, None]
    w = x ** 3 * (10 - 15 * x + 6 * x * x)
    return (1 - w) * a + w * b


def _entry_fraction(poly: np.ndarray, geometry) -> float | None:
    """Arc fraction where `poly` first enters `geometry` (None if it never does)."""
    if geometry is None:
        return None
    import shapely

    pts = resample_polyline(poly, max(int(polyline_length(poly) / 0.5), 2))
    inside = shapely.contains_xy(geometry, pts[:, 0], pts[:, 1])
    if not inside.any():
        return None
    return float(np.argmax(inside) / (len(pts) - 1))


def route_polyline(net, ids: list[int], ego_xy, goal_geometry=None, speed: float = 0.0
                   ) -> np.ndarray:
    """Gamma's polyline along the lanelet route `ids`, from KEEP_BEHIND_M behind the ego's
    projection on its lanelet (vehicles following the ego are placed along the real lane,
    not along Gamma's straight extension).

    A lane change (one or more lateral steps within a section) is blended from the source
    lane's centreline to the target lane's over the section, stretched backwards over up to
    max(LANE_CHANGE_M, LANE_CHANGE_S * speed) of route lanelets that have the same lateral
    counterpart leading into the target lanelet, starting no earlier than the ego and ending
    where the target centreline enters `goal_geometry` (the goal, when it lies in the target
    lane), but never shorter than max(MIN_CHANGE_M, MIN_CHANGE_S * speed) where the lanes
    are that long (`speed`: the ego's start speed)."""
    reach = max(LANE_CHANGE_M, LANE_CHANGE_S * speed)
    shortest = max(MIN_CHANGE_M, MIN_CHANGE_S * speed)
    rel = relations(net, ids)
    groups: list[list[int]] = []
    for lid, r in zip(ids, rel):
        if r == "change":
            groups[-1].append(lid)
        else:
            groups.append([lid])
    first = np.asarray(net.find_lanelet_by_id(ids[0]).center_vertices, float)
    s_ego = float(LineString(first).project(Point(np.asarray(ego_xy, float)))) \
        if len(first) > 1 else 0.0
    pieces: list[np.ndarray] = []
    consumed: set[int] = set()          # group indices drawn inside a later blend
    windows: dict[int, tuple[int, np.ndarray]] = {}
    for gi, group in enumerate(groups):
        if len(group) == 1:
            continue
        steps = _steps(net, group)
        src, dst = [group[0]], [group[-1]]
        k = gi - 1
        while k >= 0 and len(groups[k]) == 1 and k not in consumed and \
                polyline_length(_chain(net, src)) < reach:
            twin = _counterpart(net, groups[k][0], steps)
            if twin is None or dst[0] not in net.find_lanelet_by_id(twin).successor:
                break
            src.insert(0, groups[k][0])
            dst.insert(0, twin)
            consumed.add(k)
            k -= 1
        source, target = _chain(net, src), _chain(net, dst)
        length = max(polyline_length(source), 1e-6)
        u0 = s_ego / length if k < 0 else 0.0
        u0 = min(max(u0, 0.0), 1.0)
        u1 = 1.0
        enter = _entry_fraction(_chain(net, [group[-1]]), goal_geometry)
        if enter is not None:
            tail = polyline_length(_chain(net, [group[-1]]))
            u1 = 1.0 - (1.0 - enter) * tail / length
        u1 = min(max(u1, u0 + shortest / length), 1.0)
        windows[gi] = (k + 1, _blend(source, target, u0, u1))
    starts = {lo: gi for gi, (lo, _) in windows.items()}
    gi = 0
    while gi < len(groups):
        if gi in starts:
            end = starts[gi]
            pieces.append(windows[end][1])
            gi = end + 1
            continue
        pieces.append(_chain(net, groups[gi][:1]))
        gi += 1
    poly = np.vstack(pieces)
    return _cut_at(drop_repeated_points(poly), s_ego - KEEP_BEHIND_M)


def _cut_at(poly: np.ndarray, s_cut: float) -> np.ndarray:
    """The polyline from arc length s_cut on."""
    cum = arc_lengths(poly)
    if s_cut <= 0.0 or s_cut >= cum[-1] - 1e-6:
        return poly
    k = int(np.searchsorted(cum, s_cut, side="right"))
    f = (s_cut - cum[k - 1]) / max(cum[k] - cum[k - 1], 1e-12)
    p = poly[k - 1] + f * (poly[k] - poly[k - 1])
    return np.vstack([p, poly[k:]])


def extension(net, last: int, metres: float = EXTEND_PAST_GOAL) -> list[int]:
    """The first successors after lanelet `last`, up to `metres` of centreline."""
    out, cur, got, seen = [], last, 0.0, {last}
    while got < metres:
        succ = net.find_lanelet_by_id(cur).successor
        nxt = next((s for s in succ if s not in seen), None)
        if nxt is None:
            break
        out.append(int(nxt))
        got += polyline_length(np.asarray(net.find_lanelet_by_id(nxt).center_vertices, float))
        seen.add(nxt)
        cur = nxt
    return out


def centrelines(net, ids: list[int]) -> np.ndarray:
    """The lanelets' centrelines joined (empty (0, 2) for no ids)."""
    return _chain(net, ids) if ids else np.zeros((0, 2))
