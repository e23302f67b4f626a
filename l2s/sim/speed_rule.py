"""The desired speed of a CommonRoad import, derived from its goal (one rule, one place).

A CommonRoad goal states where and when to be, and sometimes how fast: its velocity interval
is a condition *at the goal*, not a cruise speed. So the planner's desired speed each cycle is
the lowest of (except where a bullet says it replaces one)
- the cruise speed: the speed limit of the file's MAX_SPEED signs where Gamma runs on a
  signed lanelet, else the larger of the ego's start speed (the recorded traffic around it
  drove that fast and does not react) and DEFAULT_CRUISE; a lower limit ahead is met by a
  gentle braking (LIMIT_DECEL) that reaches it where its lanelet begins;
- the arrival speed (goal windows that open later): the speed that reaches the goal region's
  middle at the window's middle, bounded like the deadline speed below (it replaces the
  cruise speed there: a recorded car that was faster than the cruise speed is followed);
  once in the region before the window opens, the current speed (no reason to overtake),
  capped so as not to leave the region before it closes;
- the deadline speed (goal windows already open): where the cruise speed would enter the
  goal region after its window closes, the speed that enters it DEADLINE_SLACK_S before
  that (re-planned every cycle, so a slow start is made up later), at most DEADLINE_FACTOR
  times the cruise speed and never above a signed limit (the recorded traffic of the pool
  drove faster than DEFAULT_CRUISE: ZAM_ACC-1_1 starts standing 750 m and 55 s from its
  goal, a 13.9 m/s average);
- with a goal velocity interval [lo, hi]: the speed of a gentle braking (GOAL_DECEL) that
  enters the goal region at the target speed (the cruise speed clipped into the interval,
  a margin inside its bounds); inside the region the desired speed is clipped into the
  interval itself.
Generated scenarios have no rule (None) and keep their constant desired speed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_CRUISE = 14.0      # m/s, the generated suites' highest desired speed
GOAL_DECEL = 1.0           # m/s^2, braking towards the goal velocity (the planner lags)
LIMIT_DECEL = 1.0          # m/s^2, braking towards a lower speed limit ahead
ENTRY_MARGIN_M = 1.0       # reach the target speed this far inside the goal region
DEADLINE_SLACK_S = 1.0     # enter a closing goal window this long before it closes
DEADLINE_FACTOR = 1.5      # the deadline speed is at most this times the cruise speed


@dataclass(frozen=True)
class SpeedRule:
    """cruise: m/s without a sign; limits: (s_from, s_to, v_max) rows along Gamma;
    goal_velocity: the target goal state's velocity interval, if it has one."""

    cruise: float
    limits: tuple[tuple[float, float, float], ...] = ()
    goal_velocity: tuple[float, float] | None = None
    # False for a time-only goal (be safe until its window; its region is only the end of
    # the survival route l2s drives towards), whose arrival speed stays below the cruise
    positioned: bool = True
    # the target goal state's orientation interval (rad), if it has one: the arrival box's
    # heading (envelope.goal_arrival); the speed rule itself does not read it
    goal_orientation: tuple[float, float] | None = None

    def cruise_at(self, s: float) -> float:
        """The signed limit at s (else the cruise speed), and no faster than a braking at
        LIMIT_DECEL that meets each lower limit ahead where its stretch begins."""
        limit = self.signed_limit(s)
        v = float(self.cruise) if limit is None else limit
        for lo, _, v_lim in self.limits:
            if lo > s:
                v = min(v, float(np.sqrt(v_lim ** 2 + 2.0 * LIMIT_DECEL * (lo - s))))
        return v

    def signed_limit(self, s: float) -> float | None:
        """The lowest MAX_SPEED sign's limit at s (None: no sign there)."""
        here = [v for lo, hi, v in self.limits if lo <= s <= hi]
        return float(min(here)) if here else None

    def deadline_speed(self, s: float, t: float, goal) -> float:
        """The speed that enters the goal region DEADLINE_SLACK_S before its window closes,
        bounded as the module says (0 once inside the region or past the window)."""
        to_go = goal.s_lo + ENTRY_MARGIN_M - s
        if to_go <= 0.0 or t >= goal.t_hi or not np.isfinite(goal.t_hi):
            return 0.0
        need = to_go / max(goal.t_hi - t - DEADLINE_SLACK_S, 0.5)
        cap = DEADLINE_FACTOR * self.cruise_at(s)
        limit = self.signed_limit(s)
        return float(min(need, cap, np.inf if limit is None else limit))

    def arrival_speed(self, s: float, t: float, goal) -> float:
        """The speed that reaches the goal region's middle at its window's middle (a window
        that opens later), at most DEADLINE_FACTOR times the cruise speed and never above a
        signed limit: the cruise speed alone left USA_US101-27_1 (104 m in 7-8 s, cruise
        14 m/s, a leader in between) 8 m short when the window closed. A time-only goal's
        stays below the cruise speed (racing to the end of the survival route at 25 m/s
        took DEU_A9-1_2 off the road)."""
        dt_left = max(0.5 * (goal.t_lo + goal.t_hi) - t, 0.5)
        need = max((0.5 * (goal.s_lo + goal.s_hi) - s) / dt_left, 0.0)
        if not self.positioned:
            return float(min(need, self.cruise_at(s)))
        limit = self.signed_limit(s)
        return float(min(need, DEADLINE_FACTOR * self.cruise_at(s),
                         np.inf if limit is None else limit))

    def target_speed(self, s: float) -> float | None:
        """The speed to enter the goal region with (None without a velocity interval)."""
        if self.goal_velocity is None:
            return None
        lo, hi = self.goal_velocity
        margin = min(0.5, 0.25 * (hi - lo))
        return float(np.clip(self.cruise_at(s), lo + margin, hi - margin))

    def desired(self, s: float, t: float, goal, v_now: float | None = None) -> float:
        """Desired speed at arc length s, time t and speed v_now for the target `goal`."""
        v = self.cruise_at(s)
        if goal.t_lo <= t:
            v = max(v, self.deadline_speed(s, t, goal))
        if goal.t_lo > t and s >= goal.s_lo and v_now is not None:
            # in the region before its window: keep the speed, but do not leave it early
            v = min(v, v_now, max((goal.s_hi - 1.0 - s) / max(goal.t_hi - t, 0.5), 0.0))
        elif goal.t_lo > t:
            v = self.arrival_speed(s, t, goal)
        v_goal = self.target_speed(s)
        if v_goal is not None:
            lo, hi = self.goal_velocity
            margin = min(0.5, 0.25 * (hi - lo))
            if s < goal.s_lo + ENTRY_MARGIN_M:
                to_go = goal.s_lo + ENTRY_MARGIN_M - s
                v = min(v, float(np.sqrt(v_goal ** 2 + 2.0 * GOAL_DECEL * to_go)))
            if s >= goal.s_lo:
                v = float(np.clip(v, lo + margin, hi - margin))
        return float(max(v, 0.0))
