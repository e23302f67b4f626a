"""CommonRoad obstacles as l2s obstacles: CommonRoad's own occupancies, boxed per step.

Each step's footprint is commonroad-io's occupancy (`occupancy_at_time` / the prediction's
occupancy set: the obstacle shape moved the way commonroad-io moves it, centre offset and
shape orientation included), so the obstacles stand where CommonRoad's collision checker
sees them. l2s's planner screens with one oriented box per obstacle and step: a rectangle is
kept exactly; a circle, polygon or shape group becomes the smallest box aligned with the
obstacle's heading that holds it (conservative; the exact verdict is CommonRoad's checker).

Time: episode step k is CommonRoad time step t0 + k (t0 = the planning problem's initial
time step), so an obstacle's `first_step` is its initial time step minus t0 (negative when it
entered before t0) and it is absent outside [initial, final] time step (it appears and
vanishes as in the file). Static obstacles are present throughout.
"""
from __future__ import annotations

import numpy as np

from l2s.sim.scenario import Obstacle, ScenarioError

COORD_MAX_M = 1e6          # |x|, |y| beyond this are not a road (1e300 overflows the tables)


def shape_box(shape, heading: float) -> tuple[float, float, float, float, float]:
    """(x, y, psi, length, width) of a box holding the occupancy `shape`: the rectangle
    itself, else the tightest box aligned with `heading` (circles, polygons, groups)."""
    if type(shape).__name__ == "Rectangle":
        c = np.asarray(shape.center, float)
        return float(c[0]), float(c[1]), float(shape.orientation), float(shape.length), \
            float(shape.width)
    ax = np.array([np.cos(heading), np.sin(heading)])
    ay = np.array([-ax[1], ax[0]])
    lo = np.array([np.inf, np.inf])
    hi = -lo
    for part in _parts(shape):
        if type(part).__name__ == "Circle":
            c = np.asarray(part.center, float)
            mid = np.array([c @ ax, c @ ay])
            lo, hi = np.minimum(lo, mid - part.radius), np.maximum(hi, mid + part.radius)
        else:
            v = np.asarray(part.vertices, float)
            proj = np.column_stack([v @ ax, v @ ay])
            lo, hi = np.minimum(lo, proj.min(axis=0)), np.maximum(hi, proj.max(axis=0))
    mid = 0.5 * (lo + hi)
    centre = mid[0] * ax + mid[1] * ay
    return float(centre[0]), float(centre[1]), float(heading), float(hi[0] - lo[0]), \
        float(hi[1] - lo[1])


def _parts(shape) -> list:
    return list(shape.shapes) if hasattr(shape, "shapes") else [shape]


def _heading(state) -> float:
    psi = getattr(state, "orientation", 0.0) if state is not None else 0.0
    try:
        return float(psi)
    except TypeError:            # an uncertain orientation (AngleInterval): its middle
        return float(0.5 * (psi.start + psi.end))


def _speed(state) -> float:
    v = getattr(state, "velocity", None) if state is not None else None
    try:
        return float(v) if v is not None else 0.0
    except TypeError:
        return float(0.5 * (v.start + v.end))


def _occupancies(o) -> list[tuple[int, object, object]]:
    """[(time_step, occupancy shape, state)] from the initial step to the last predicted."""
    t_init = int(o.initial_state.time_step)
    rows = [(t_init, o.occupancy_at_time(t_init).shape, o.initial_state)]
    pred = o.prediction
    if pred is None:
        return rows
    if not hasattr(pred, "trajectory"):
        raise ScenarioError(f"obstacle {o.obstacle_id} has a set-based prediction; l2s needs "
                            "a trajectory prediction (one state per time step)")
    states = {int(st.time_step): st for st in pred.trajectory.state_list}
    for occ in sorted(pred.occupancy_set, key=lambda oc: int(oc.time_step)):
        t = int(occ.time_step)
        if t > rows[-1][0]:
            if t != rows[-1][0] + 1:
                raise ScenarioError(f"obstacle {o.obstacle_id}'s trajectory skips time steps "
                                    f"{rows[-1][0] + 1}..{t - 1}")
            rows.append((t, occ.shape, states.get(t)))
    return rows


def check_finite(what: str, values, fields: tuple[str, ...], limit: float = COORD_MAX_M,
                 steps=None) -> None:
    """ScenarioError naming `what`, the field and (rows of a trajectory) the time step when a
    value is NaN, infinite or beyond `limit` (metres; angles and speeds share the bound)."""
    arr = np.asarray(values, float).reshape(-1, len(fields))
    bad = ~np.isfinite(arr) | (np.abs(np.nan_to_num(arr, nan=0.0)) > limit)
    if bad.any():
        row, col = map(int, np.argwhere(bad)[0])
        at = f" at time step {int(steps[row])}" if steps is not None else ""
        value = float(arr[row, col])
        raise ScenarioError(f"{what}: {fields[col]} = {value!r}{at} is not a finite "
                            f"value within +-{limit:g}")


def dynamic_obstacle(o, t0: int) -> Obstacle | None:
    """The l2s obstacle of a CommonRoad dynamic obstacle (None if it left before t0)."""
    rows = _occupancies(o)
    if rows[-1][0] < t0:
        return None
    boxes = np.array([shape_box(shape, _heading(st)) for _, shape, st in rows])
    speed = np.array([_speed(st) for _, _, st in rows])
    check_finite(f"obstacle {o.obstacle_id}", np.column_stack([boxes, speed]),
                 ("x", "y", "orientation", "length", "width", "velocity"),
                 steps=[t for t, _, _ in rows])
    return Obstacle(id=int(o.obstacle_id), length=float(boxes[:, 3].max()),
                    width=float(boxes[:, 4].max()), poses=boxes[:, :3].copy(), speed=speed,
                    first_step=rows[0][0] - t0, kind=str(o.obstacle_type.value))


def static_obstacle(o) -> Obstacle:
    """A static obstacle: one pose, present at every step of the episode."""
    box = shape_box(o.occupancy_at_time(0).shape, _heading(o.initial_state))
    check_finite(f"obstacle {o.obstacle_id}", box, ("x", "y", "orientation", "length", "width"))
    x, y, psi, length, width = box
    return Obstacle(id=int(o.obstacle_id), length=length, width=width,
                    poses=np.array([[x, y, psi]]), speed=np.zeros(1), first_step=0,
                    kind=str(o.obstacle_type.value), static=True)


def obstacles_of(cr, t0: int) -> list[Obstacle]:
    """Every dynamic and static obstacle of the scenario that is present at or after t0
    (environment and phantom obstacles are not on the road and CommonRoad's collision
    checker ignores them too)."""
    out = [ob for ob in (dynamic_obstacle(o, t0) for o in cr.dynamic_obstacles)
           if ob is not None]
    return out + [static_obstacle(o) for o in cr.static_obstacles]
