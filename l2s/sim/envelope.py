"""The action domain of a CommonRoad cycle: the goal states a real scene needs.

The paper's domain ([-5, 5] m x [0, 15] m/s x [0.3, 1.5] s, `PAPER_DOMAIN`) was made for its
synthetic two-lane road at urban speeds. Real files outgrow it three ways (issue 12's
measurements on the pool): highway starts at 20-43 m/s have no candidate that keeps their
speed; lanes narrower than 5 m put most lateral samples off the road; and at slow speeds a
lateral move within 1.5 s needs more curvature rate than the car's steering has. So a
CommonRoad run samples, each cycle:
- d: the drivable width at the ego less the car's half width, within the paper's +-5 m,
  always including the reference line and the ego's own offset (no grid point lies off the
  road; a narrow road gets the grid's full lateral resolution; an open junction beside a
  corner does not spread the grid over 14 m, most of it past the corner's centre);
- s_dot: 0 to SPEED_FACTOR times the fastest of the ego's speed, the cycle's desired speed
  and the cruise speed (the file's speed limit where it has one), at least the paper's
  15 m/s;
- tau: the paper's [0.3, 1.5] s. Up to the 3 s horizon was tried: B800 on the pool's 141
  files gained 4 successes (93 to 97, in a variant with the stop kept on the speed axis), but
  DEU_Flensburg failed in B800 and B125 with it (docs/commonroad.md, "Operating envelope");
  a slow car's lateral move is helped instead by the d grid passing through the lane
  centre (`l2s.planner.sampling.through`).
Generated scenarios keep the paper's domain (their table is the paper's), and so do the
settings that plan around the agent's proposal (`Episode.problem`).

A CommonRoad cycle also carries its goal as an arrival box (`goal_arrival`): candidates are
checked up to the step they enter the goal, where the run ends. Every setting gets it.
"""
from __future__ import annotations

import numpy as np

from l2s.core.action import ACTION_HIGH, ACTION_LOW, ActionDomain
from l2s.planner.problem import UNBOUNDED, Arrival

SPEED_FACTOR = 1.25          # headroom above the fastest relevant speed


def scenario_domain(path, road, ego_s: float, ego_d: float, speeds: tuple[float, ...],
                    half_width: float) -> ActionDomain:
    """The domain at arc length `ego_s`; `speeds`: the ego's, the desired and the cruise
    speed (any of them may be repeated)."""
    left = float(np.interp(ego_s, path.s, road.d_left)) - half_width
    right = float(np.interp(ego_s, path.s, road.d_right)) + half_width
    d_hi = max(min(left, float(ACTION_HIGH[0])), 0.0, float(ego_d))
    d_lo = min(max(right, float(ACTION_LOW[0])), 0.0, float(ego_d))
    v_hi = max(float(ACTION_HIGH[1]), SPEED_FACTOR * max(float(v) for v in speeds))
    return ActionDomain([d_lo, ACTION_LOW[1], ACTION_LOW[2]], [d_hi, v_hi, ACTION_HIGH[2]])


def goal_arrival(goal, kind: str | None, velocity, t_now: float) -> Arrival:
    """The goal box a CommonRoad cycle's candidates may end their checks in
    (`l2s.planner.problem.Arrival`): the target's s/d box on Gamma, its time window from
    `t_now` and the goal state's velocity interval. A time-only goal (kind "time") is met
    anywhere once its window opens, so its box spans all of Gamma."""
    t_lo, t_hi = goal.t_lo - t_now, goal.t_hi - t_now
    v_lo, v_hi = (0.0, UNBOUNDED) if velocity is None else (float(velocity[0]), float(velocity[1]))
    if kind == "time":
        return Arrival(-UNBOUNDED, UNBOUNDED, -UNBOUNDED, UNBOUNDED, t_lo, t_hi, v_lo, v_hi)
    return Arrival(float(goal.s_lo), float(goal.s_hi), float(goal.d_lo), float(goal.d_hi),
                   t_lo, t_hi, v_lo, v_hi)
