"""A CommonRoad planning problem's goal states, and the planning target l2s derives on Gamma.

CommonRoad's goal is a list of goal states; reaching any one succeeds. Each has a time-step
interval (always), optionally a position (lanelets, which commonroad-io turns into a
ShapeGroup of their polygons, or a Rectangle, Circle, Polygon or ShapeGroup), a velocity
and an orientation interval; the last two are conditions on the state at the goal.
Success is CommonRoad's own `GoalRegion.is_reached`; l2s only needs a *target* for the
planner's desired speed, the reward's progress and the observation (`Scenario.goal`, an s/d
box on Gamma with a time window), derived here:
- goal lanelets of a goal state: the ones the file names; for a shape, the lanelets whose
  centreline runs inside it for GOAL_CENTRELINE_M (agreeing with its orientation interval,
  if any), else the lanelets it overlaps; routes prefer to end on those that run inside at
  least half as far as the farthest does;
- the target of a goal state: the first stretch of Gamma whose points lie in the goal shape
  (and, with an orientation interval, where Gamma's heading lies in it, if it does anywhere
  ahead) and that ends ahead of the ego, from the ego on (the s-interval), with the shape's
  lateral extent across Gamma there (the d-interval), and the goal state's time window
  relative to the initial time step;
- a goal state without a position (time only: be safe until the window) targets the last
  TIME_ONLY_REGION_M of the route the ego is on (its survival route).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point
from shapely.ops import unary_union

from l2s.sim.scenario import Goal

GOAL_CENTRELINE_M = 1.0
GOAL_SHARE = 0.5
TIME_ONLY_REGION_M = 20.0
OPPOSED_RAD = 0.5 * np.pi   # a goal heading this far beyond Gamma's everywhere: unreachable
SAMPLE_M = 0.25            # Gamma is sampled this finely to find where it enters the goal


@dataclass(frozen=True)
class GoalState:
    """One goal state of a planning problem, in l2s's terms."""

    index: int
    kind: str                                  # "lanelets", a shape class name, or "time"
    geometry: object | None                    # shapely geometry of the position, or None
    lanelets: frozenset[int]                   # goal lanelets (empty for a time-only goal)
    preferred: frozenset[int]                  # the goal lanelets routes should end on
    steps: tuple[int, int]                     # time-step interval (absolute)
    velocity: tuple[float, float] | None
    orientation: tuple[float, float] | None

    @property
    def positioned(self) -> bool:
        return self.geometry is not None


def _interval(gs, name: str) -> tuple[float, float] | None:
    if not gs.has_value(name):
        return None
    iv = getattr(gs, name)
    if hasattr(iv, "start"):
        return float(iv.start), float(iv.end)
    return float(iv), float(iv)


def _geometry(shape):
    """The region `contains_point` tests. A Circle's own `shapely_object` has half its
    radius (commonroad-io 2024.3), while its `contains_point` uses the radius: build it."""
    parts = list(shape.shapes) if hasattr(shape, "shapes") else [shape]
    return unary_union([Point(*np.asarray(p.center, float)).buffer(float(p.radius), 64)
                        if type(p).__name__ == "Circle" else p.shapely_object
                        for p in parts]).buffer(0)


def angle_beyond(psi, iv: tuple[float, float]):
    """How far heading(s) psi lie outside the orientation interval iv (rad, wrapped; <= 0
    inside it)."""
    mid, half = 0.5 * (iv[0] + iv[1]), 0.5 * (iv[1] - iv[0])
    return np.abs(np.arctan2(np.sin(psi - mid), np.cos(psi - mid))) - half


def _angle_in(psi: float, iv: tuple[float, float], tol: float) -> bool:
    return bool(angle_beyond(psi, iv) <= tol)


def shape_lanelets(net, geometry, orientation=None) -> tuple[set[int], set[int]]:
    """(goal lanelets, preferred ones) of a goal shape: the lanelets whose centreline runs
    inside `geometry` for >= GOAL_CENTRELINE_M with a heading within the orientation interval
    + 0.3 rad there, else the lanelets it overlaps; preferred are those that run inside at
    least GOAL_SHARE of the farthest any does (a turn that clips a corner of a goal lying
    along the straight lane is a goal lanelet, but not a preferred one)."""
    inside_m, overlaps = {}, set()
    shapely.prepare(geometry)
    for ll in net.lanelets:
        c = np.asarray(ll.center_vertices, float)
        if not shapely.intersects(geometry, ll.polygon.shapely_object):
            continue
        overlaps.add(int(ll.lanelet_id))
        inside = LineString(c).intersection(geometry) if len(c) > 1 else None
        if inside is None or inside.length < GOAL_CENTRELINE_M:
            continue
        if orientation is not None:
            seg = np.diff(c, axis=0)
            mid = 0.5 * (c[1:] + c[:-1])
            ok = shapely.contains_xy(geometry, mid[:, 0], mid[:, 1])
            psi = np.arctan2(seg[:, 1], seg[:, 0])[ok] if ok.any() else np.arctan2(
                seg[:, 1], seg[:, 0])
            if not any(_angle_in(float(p), orientation, 0.3) for p in psi):
                continue
        inside_m[int(ll.lanelet_id)] = float(inside.length)
    if not inside_m:
        return overlaps, overlaps
    best = max(inside_m.values())
    return set(inside_m), {lid for lid, m in inside_m.items() if m >= GOAL_SHARE * best}


def goal_states(pp, net) -> list[GoalState]:
    """Every goal state of the planning problem `pp`."""
    given = pp.goal.lanelets_of_goal_position or {}
    out = []
    for i, gs in enumerate(pp.goal.state_list):
        steps = _interval(gs, "time_step")
        steps = (int(steps[0]), int(steps[1]))
        velocity, orientation = _interval(gs, "velocity"), _interval(gs, "orientation")
        if not gs.has_value("position"):
            out.append(GoalState(i, "time", None, frozenset(), frozenset(), steps, velocity,
                                 orientation))
            continue
        geometry = _geometry(gs.position)
        if i in given:
            kind, lanelets = "lanelets", {int(x) for x in given[i]}
            preferred = lanelets
        else:
            kind = type(gs.position).__name__
            lanelets, preferred = shape_lanelets(net, geometry, orientation)
        out.append(GoalState(i, kind, geometry, frozenset(lanelets), frozenset(preferred),
                             steps, velocity, orientation))
    return out


def describe(g: GoalState) -> str:
    what = {"time": "time only", "lanelets": f"lanelets {sorted(g.lanelets)}"}.get(g.kind, g.kind)
    return f"goal state {g.index} ({what}, time steps {g.steps[0]}..{g.steps[1]})"


def stretch_on_gamma(path, geometry, s_from: float, orientation=None
                     ) -> tuple[str, tuple[float, float] | None]:
    """('ahead', (s_lo, s_hi)): the first stretch of Gamma inside `geometry` that ends past
    s_from; ('behind', (s_lo, s_hi)) if Gamma passes through it only before s_from;
    ('off', None) if Gamma never does. With an orientation interval, only where Gamma's
    heading lies in it, if it ever does there (else where the position alone is met)."""
    s = np.arange(path.s_min, path.s_max, SAMPLE_M)
    x, y = path.to_cartesian(s, np.zeros_like(s))
    inside = shapely.contains_xy(geometry, x, y)
    if not inside.any():
        return "off", None
    if orientation is not None:
        heading_ok = angle_beyond(path.heading_at(s), orientation) <= 0.0
        if (inside & heading_ok & (s > s_from)).any():
            inside = inside & heading_ok
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    runs = [(float(s[a]), float(s[b - 1])) for a, b in zip(edges[::2], edges[1::2])]
    ahead = [r for r in runs if r[1] > s_from + 1e-6]
    if ahead:
        return "ahead", ahead[0]
    return "behind", runs[-1]


def lateral_extent(path, geometry, s_lo: float, s_hi: float, reach: float = 10.0
                   ) -> tuple[float, float]:
    """The goal shape's extent across Gamma over [s_lo, s_hi] (the piece holding Gamma)."""
    s = np.linspace(s_lo, s_hi, max(int((s_hi - s_lo) / 1.0) + 2, 2))
    fr = path.frame_at(s)
    nx, ny = -fr["sin"], fr["cos"]
    lo, hi = 0.0, 0.0
    for k in range(len(s)):
        d = np.linspace(-reach, reach, 161)
        px, py = fr["x"][k] + d * nx[k], fr["y"][k] + d * ny[k]
        inside = shapely.contains_xy(geometry, px, py)
        if not inside[80]:
            continue
        left = 80
        while left > 0 and inside[left - 1]:
            left -= 1
        right = 80
        while right < 160 and inside[right + 1]:
            right += 1
        lo, hi = min(lo, float(d[left])), max(hi, float(d[right]))
    return min(lo, -0.5), max(hi, 0.5)


def opposes_gamma(path, run: tuple[float, float], orientation) -> bool:
    """Whether the orientation interval lies more than OPPOSED_RAD beyond Gamma's heading at
    every point of the goal stretch `run`: a car driving forward along the lanes cannot face
    that way there (DEU_Muc-1_1 asks for east on a lane that runs west)."""
    if orientation is None:
        return False
    psi = path.heading_at(np.linspace(run[0], run[1], 16))
    return bool(angle_beyond(psi, orientation).min() > OPPOSED_RAD)


def target_goal(path, g: GoalState, s_ego: float, t0: int, dt: float, s_route_end: float
                ) -> tuple[str, Goal | None]:
    """The planning target of goal state `g` on Gamma: ('ok', Goal), or ('behind' | 'off' |
    'opposed', None). Times are relative to the initial time step t0."""
    t_lo = max(g.steps[0] - t0, 0) * dt
    t_hi = (g.steps[1] - t0) * dt
    if g.geometry is None:
        s_hi = max(s_route_end, s_ego + 1.0)
        s_lo = max(s_hi - TIME_ONLY_REGION_M, s_ego)
        return "ok", Goal(float(s_lo), float(s_hi), -2.0, 2.0, float(t_lo), float(t_hi))
    where, run = stretch_on_gamma(path, g.geometry, s_ego, g.orientation)
    if where != "ahead":
        return where, None
    if opposes_gamma(path, run, g.orientation):
        return "opposed", None
    d_lo, d_hi = lateral_extent(path, g.geometry, *run)
    s_lo = max(run[0], s_ego)          # an ego that starts inside: the part ahead of it
    return "ok", Goal(s_lo, run[1], d_lo, d_hi, float(t_lo), float(t_hi))
