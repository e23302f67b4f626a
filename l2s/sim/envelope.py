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
- tau: the paper's [0.3, 1.5] s, the range an agent's proposal is mapped into; a uniform
  grid in this domain (the B settings, every uniform fallback) spans tau to the 3 s horizon
  (`PlannerConfig.scene_grid_tau_max`, set by `ks_model.planning_config`;
  `l2s.planner.sampling.reachable_speeds`): a lateral move over 3 s asks less curvature rate
  than one within 1.5 s (docs/commonroad.md, "Operating envelope"). A slow car's lateral
  move is also helped by the d grid passing through the lane centre
  (`l2s.planner.sampling.through`).
Generated scenarios keep the paper's domain (their table is the paper's), and so do the
settings that plan around the agent's proposal (`Episode.problem`).

A CommonRoad cycle with a positioned goal also carries it as an arrival box
(`goal_arrival`): candidates are checked against the road up to the step they enter the
goal, where the run ends (the car's limits still to the horizon). Every setting gets it.
"""
from __future__ import annotations

import numpy as np

from l2s.core.action import ACTION_HIGH, ACTION_LOW, ActionDomain
from l2s.planner.problem import UNBOUNDED, Arrival

SPEED_FACTOR = 1.25          # headroom above the fastest relevant speed
# an arrival counts this far inside the goal box: the KS car lags its plan by centimetres,
# and a plan arriving at the box's far end left CHN_Sha-15_3 past its goal lanelet
ARRIVAL_MARGIN_S = 1.0       # m
ARRIVAL_MARGIN_D = 0.2       # m
ARRIVAL_MARGIN_V = 0.5       # m/s
# none for the heading: USA_US101-22_1's lane runs 0.018 rad inside its goal's orientation
# interval, and a 0.05 rad margin left no plan arriving there
ARRIVAL_MARGIN_YAW = 0.0     # rad
FULL_TURN = 2.0 * np.pi - 0.01   # rad: an orientation interval this wide does not bind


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


def goal_arrival(goal, positioned: bool, velocity, t_now: float, orientation=None
                 ) -> Arrival | None:
    """The goal box a CommonRoad cycle's candidates may end their road checks in
    (`l2s.planner.problem.Arrival`): the target's s/d box on Gamma, its time window from
    `t_now`, the goal state's velocity interval and its orientation interval (the speed
    rule's `positioned`, `goal_velocity` and `goal_orientation`). None for a time-only
    goal: it is met anywhere once its window opens, so the box would be all of Gamma, and a
    plan unchecked beyond the window pulled DEU_A9-1_2 off the road before it."""
    if not positioned:
        return None
    t_lo, t_hi = goal.t_lo - t_now, goal.t_hi - t_now
    v_lo, v_hi = (0.0, UNBOUNDED) if velocity is None else (float(velocity[0]), float(velocity[1]))
    s_lo, s_hi = _shrunk(goal.s_lo, goal.s_hi, ARRIVAL_MARGIN_S)
    d_lo, d_hi = _shrunk(goal.d_lo, goal.d_hi, ARRIVAL_MARGIN_D)
    v_lo, v_hi = _shrunk(v_lo, v_hi, ARRIVAL_MARGIN_V)
    yaw_mid, yaw_half = 0.0, UNBOUNDED
    if orientation is not None and 0.0 <= float(orientation[1]) - float(orientation[0]) < FULL_TURN:
        lo, hi = _shrunk(float(orientation[0]), float(orientation[1]), ARRIVAL_MARGIN_YAW)
        yaw_mid, yaw_half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return Arrival(s_lo, s_hi, d_lo, d_hi, t_lo, t_hi, v_lo, v_hi, yaw_mid, yaw_half)


def _shrunk(lo: float, hi: float, margin: float) -> tuple[float, float]:
    """[lo, hi] less `margin` at each end, at most a quarter of its width each."""
    m = min(margin, 0.25 * (hi - lo))
    return float(lo + m), float(hi - m)
