"""The desired speed of CommonRoad imports (speed_rule.py): goal velocity at the goal only,
speed limits where signed, arrival timing, waiting inside the goal."""
import numpy as np
import pytest

from l2s.sim.scenario import Goal
from l2s.sim.speed_rule import (DEADLINE_FACTOR, DEADLINE_SLACK_S, GOAL_DECEL, LIMIT_DECEL,
                                 SpeedRule)

GOAL = Goal(100.0, 120.0, -1.5, 1.5, 0.0, 30.0)


def test_goal_velocity_brakes_into_the_goal_instead_of_crawling_from_the_start():
    rule = SpeedRule(cruise=14.0, goal_velocity=(0.0, 1.0))
    assert rule.desired(0.0, 0.0, GOAL) == pytest.approx(14.0)       # far away: cruise
    v_target = 0.75             # cruise clipped into [0 + m, 1 - m], m = min(0.5, 1/4)
    for s in (60.0, 90.0, 99.5):
        expect = min(14.0, np.sqrt(v_target ** 2 + 2 * GOAL_DECEL * (101.0 - s)))
        assert rule.desired(s, 0.0, GOAL) == pytest.approx(expect)
    assert rule.desired(110.0, 0.0, GOAL) == pytest.approx(v_target)  # inside: in the interval


def test_goal_velocity_above_cruise_is_reached_not_exceeded():
    rule = SpeedRule(cruise=10.0, goal_velocity=(15.0, 20.0))
    assert rule.desired(110.0, 0.0, GOAL) == pytest.approx(15.5)
    assert rule.desired(0.0, 0.0, GOAL) == pytest.approx(10.0)


def test_speed_limits_apply_where_signed_and_are_met_by_braking_before():
    rule = SpeedRule(cruise=14.0, limits=((50.0, 80.0, 5.0),))
    assert rule.desired(-100.0, 0.0, GOAL) == pytest.approx(14.0)       # 150 m before it
    assert rule.desired(60.0, 0.0, GOAL) == pytest.approx(5.0)
    assert rule.desired(40.0, 0.0, GOAL) == pytest.approx(np.sqrt(25 + 2 * LIMIT_DECEL * 10))
    assert rule.desired(90.0, 0.0, GOAL) == pytest.approx(14.0)


def test_a_later_window_sets_the_arrival_speed_and_the_ego_waits_inside():
    late = Goal(100.0, 120.0, -1.5, 1.5, 20.0, 22.0)
    rule = SpeedRule(cruise=14.0)
    assert rule.desired(0.0, 0.0, late) == pytest.approx(110.0 / 21.0)
    # inside before the window: keep the current speed, never leave before it closes
    assert rule.desired(101.0, 18.0, late, v_now=3.0) == pytest.approx(3.0)
    assert rule.desired(105.0, 15.0, late, v_now=9.0) == pytest.approx(14.0 / 7.0)


def test_a_closing_window_raises_the_speed_to_make_it_in_time():
    """750 m in 55 s from standstill (ZAM_ACC-1_1): faster than the 14 m/s cruise, bounded
    by DEADLINE_FACTOR x cruise and by a signed limit, and nothing once inside."""
    far = Goal(750.0, 760.0, -1.5, 1.5, 0.0, 55.0)
    rule = SpeedRule(cruise=14.0)
    need = (751.0 - 0.0) / (55.0 - DEADLINE_SLACK_S)
    assert rule.desired(0.0, 0.0, far) == pytest.approx(max(14.0, need))
    assert rule.desired(300.0, 40.0, far) == pytest.approx(DEADLINE_FACTOR * 14.0)  # capped
    assert rule.desired(100.0, 0.0, far) == pytest.approx(14.0)     # on time: cruise
    assert rule.desired(755.0, 50.0, far) == pytest.approx(14.0)    # inside: no deadline
    signed = SpeedRule(cruise=14.0, limits=((0.0, 800.0, 16.0),))
    assert signed.desired(300.0, 40.0, far) == pytest.approx(16.0)  # a sign is a sign
    assert GOAL.t_hi == 30.0 and rule.desired(0.0, 0.0, GOAL) == pytest.approx(14.0)


def test_a_window_that_opens_later_may_be_met_faster_than_the_cruise_speed():
    """USA_US101-27_1: 104 m to the goal's middle in 7.5 s needs 13.9 m/s; behind its leader
    it still had 34 m to go at 6 s, 22.7 m/s: above the 14 m/s cruise speed, but at most
    1.5 x cruise and never above a signed limit."""
    goal = Goal(s_lo=131.6, s_hi=133.8, d_lo=-1.0, d_hi=0.75, t_lo=7.0, t_hi=8.0)
    rule = SpeedRule(cruise=14.0)
    assert rule.desired(28.6, 0.0, goal, 13.9) == pytest.approx(104.1 / 7.5)
    assert rule.desired(112.7, 6.0, goal, 14.8) == pytest.approx(20.0 / 1.5)
    assert rule.desired(98.7, 6.0, goal, 14.8) == pytest.approx(DEADLINE_FACTOR * 14.0)
    signed = SpeedRule(cruise=14.0, limits=((0.0, 500.0, 18.0),))
    assert signed.desired(98.7, 6.0, goal, 14.8) == pytest.approx(18.0)


def test_a_time_only_goal_is_not_raced_to():
    """A time-only goal's region is only the end of the survival route: its arrival speed
    stays below the cruise speed (DEU_A9-1_2 left the road at 25 m/s racing there)."""
    goal = Goal(s_lo=200.0, s_hi=220.0, d_lo=-2.0, d_hi=2.0, t_lo=4.0, t_hi=4.0)
    assert SpeedRule(cruise=20.0, positioned=False).desired(28.6, 0.0, goal, 20.0) == 20.0
    assert SpeedRule(cruise=20.0).desired(28.6, 0.0, goal, 20.0) == pytest.approx(30.0)
