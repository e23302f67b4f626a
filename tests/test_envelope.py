"""The planner's operating envelope on CommonRoad files (issue 12): the action domain that
follows the scenario, the RL action mapped into it, standstill and highway starts judged by
CommonRoad's own goal test, a standing car that may wait behind traffic."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from l2s.core.action import PAPER_DOMAIN, ActionDomain, ActionError, from_unit, to_unit
from l2s.core.geometry import RoadBounds
from l2s.planner.config import STEERING_ONLY_REACH, PlannerConfig, ProposalReach
from l2s.planner.planner import Planner
from l2s.planner.problem import FrenetState, PlanningProblem
from l2s.planner.sampling import sample_goals, uniform_goals
from l2s.sim.commonroad_import import open_behind
from l2s.sim.commonroad_io import load_commonroad
from l2s.sim.envelope import scenario_domain
from l2s.sim.episode import STANDSTILL_SPEED, Episode, EpisodeConfig, at_rest
from l2s.sim.evaluate import run_episode
from test_commonroad_import import (base_file, goal_state, initial_state, ks_states,
                                    reached_steps, rect, set_goal, write)

DOMAINS = st.builds(
    lambda lo, hi, v, t: ActionDomain([-lo, 0.0, 0.3], [hi, v, t]),
    st.floats(0.0, 8.0), st.floats(0.0, 8.0), st.floats(1.0, 45.0), st.floats(0.3, 3.0))


# ------------------------------------------------------------------ the domain and its map
@settings(max_examples=200, deadline=None)
@given(DOMAINS, st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_unit_map_round_trips_and_keeps_the_reference_line(domain, u):
    u = np.array(u)
    g = domain.from_unit(u)
    assert np.all(g >= domain.low - 1e-12) and np.all(g <= domain.high + 1e-12)
    back = domain.to_unit(g)
    span = domain.high - domain.low
    for k in range(3):      # an empty side of an axis maps to 0 and cannot come back
        side = domain.low[0] if (k == 0 and u[0] < 0) else domain.high[0]
        if span[k] > 1e-9 and (k != 0 or abs(side) > 1e-9):
            assert back[k] == pytest.approx(u[k], abs=1e-9)
    assert domain.from_unit([0.0, u[1], u[2]])[0] == 0.0        # u_d = 0 is the lane centre


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_paper_domain_map_is_the_paper_affine_map(u):
    assert np.allclose(PAPER_DOMAIN.from_unit(u), from_unit(u))
    assert np.allclose(PAPER_DOMAIN.to_unit(from_unit(u)), to_unit(from_unit(u)))
    g = from_unit(u)
    assert np.array_equal(PAPER_DOMAIN.map_proposal(g), g)


@settings(max_examples=200, deadline=None)
@given(DOMAINS, st.lists(st.floats(-6.0, 6.0), min_size=3, max_size=3))
def test_one_goals_float_paths_equal_the_array_forms(domain, u):
    """`map_proposal`, `validate` and `clip` work one goal out on Python floats (every RL
    cycle); they give exactly what the array forms give, and refuse what they refuse."""
    g = from_unit(np.clip(u, -1.0, 1.0))
    assert np.array_equal(domain.map_proposal(g), domain.from_unit(PAPER_DOMAIN.to_unit(g)))
    raw = domain.low + (np.array(u) + 6.0) / 12.0 * (domain.high - domain.low) * 1.4 - 0.2
    assert np.array_equal(domain.clip(raw), np.clip(raw, domain.low, domain.high))
    inside = bool(np.all((raw >= domain.low - 1e-9) & (raw <= domain.high + 1e-9)))
    if inside:
        assert np.array_equal(domain.validate(raw),
                              np.minimum(np.maximum(raw, domain.low), domain.high))
    else:
        with pytest.raises(ActionError, match="outside the action domain"):
            domain.validate(raw)


def test_a_proposal_keeps_its_unit_point_in_a_scenario_domain():
    dom = ActionDomain([-1.0, 0.0, 0.3], [3.0, 37.5, 3.0])
    g = dom.map_proposal([0.0, 7.5, 0.9])                 # the paper domain's centre
    assert g.tolist() == pytest.approx([0.0, 18.75, 1.65])
    assert dom.map_proposal([-5.0, 15.0, 1.5]).tolist() == pytest.approx([-1.0, 37.5, 3.0])
    assert dom.map_proposal([2.5, 0.0, 0.3]).tolist() == pytest.approx([1.5, 0.0, 0.3])
    with pytest.raises(ActionError, match="goal.s_dot=16"):
        dom.map_proposal([0.0, 16.0, 1.0])                # proposals speak the paper's domain


@pytest.mark.parametrize("low, high, match", [
    ([1.0, 0.0, 0.3], [3.0, 15.0, 1.5], "reference line"),
    ([-1.0, -1.0, 0.3], [3.0, 15.0, 1.5], "s_dot >= 0"),
    ([-1.0, 0.0, 0.3], [3.0, np.nan, 1.5], "s_dot"),
    ([-1.0, 0.0, 2.0], [3.0, 15.0, 1.5], "tau"),
])
def test_a_bad_domain_is_refused_naming_the_field(low, high, match):
    with pytest.raises(ActionError, match=match):
        ActionDomain(low, high)


def test_scenario_grids_keep_their_count_and_pass_through_the_lane_centre():
    dom = ActionDomain([-0.4, 0.0, 0.3], [3.6, 35.0, 3.0])
    for n in (800, 605, 125, 236):
        g = uniform_goals(n, dom)
        assert g.shape == (n, 3)
        assert np.all(g >= dom.low - 1e-12) and np.all(g <= dom.high + 1e-12)
    d800 = sorted(set(np.round(uniform_goals(800, dom)[:, 0], 9)))
    assert 0.0 in d800 and len(d800) == 10
    assert 0.0 not in set(np.round(uniform_goals(800)[:, 0], 9))     # the paper's grid as it was
    speeds = sorted(set(np.round(uniform_goals(800, dom, 7.7)[:, 1], 9)))
    assert len(speeds) == 10 and 7.7 in speeds                # the desired speed is a point
    rl2 = sample_goals("RL2", dom.map_proposal([0.0, 15.0, 1.5]), domain=dom)
    assert rl2.shape == (125, 3) and rl2[:, 1].max() == pytest.approx(35.0)


def test_scenario_domain_follows_road_width_and_speed():
    from l2s.core.geometry import reference_path

    x = np.linspace(0.0, 100.0, 201)
    path = reference_path(np.column_stack([x, np.zeros_like(x)]), smoothing_m=0.0)
    road = RoadBounds.constant(path, 3.75, -1.25)
    urban = scenario_domain(path, road, 10.0, 0.05, (2.0, 8.0, 13.9), 1.1)
    assert urban.low.tolist() == pytest.approx([-0.15, 0.0, 0.3])
    assert urban.high.tolist() == pytest.approx([2.65, 17.375, 1.5])
    highway = scenario_domain(path, road, 10.0, -0.3, (33.0, 33.0, 33.0), 1.1)
    assert highway.low[0] == pytest.approx(-0.3)            # the ego's own offset is inside
    assert highway.high[1] == pytest.approx(41.25)
    junction = scenario_domain(path, RoadBounds.constant(path, 14.0, -9.0), 10.0, 0.0,
                               (5.0,), 1.1)
    assert (junction.low[0], junction.high[0]) == (-5.0, 5.0)   # never wider than the paper's


# ------------------------------------------------------------------ standing cars
def _straight(length: float = 100.0, half: float = 1.75):
    """A straight Gamma along x from -20 m to `length` (0.5 m apart) on a road `half` wide
    each side."""
    from l2s.core.geometry import reference_path

    x = np.linspace(-20.0, length, int((length + 20.0) * 2) + 1)
    path = reference_path(np.column_stack([x, np.zeros_like(x)]), smoothing_m=0.0)
    return path, RoadBounds.constant(path, half, -half)


def test_a_standing_car_neither_brakes_backwards_nor_slides():
    assert at_rest((5.0, 0.007, -0.09, 0.1, 0.002, 0.001)) == (5.0, 0.007, 0.0, 0.1, 0.0, 0.0)
    moving = (5.0, STANDSTILL_SPEED, -0.09, 0.1, 0.002, 0.001)
    assert at_rest(moving) == moving


def test_a_car_stopped_behind_traffic_can_wait():
    """From 0.007 m/s still braking at 0.09 m/s^2 every "stay" candidate of the raw state
    dips below zero speed (a reversal); from the standing state a stay is feasible."""
    from l2s.planner.collision import obstacle_table

    path, road = _straight(100.0)
    planner = Planner()
    stay = np.array([[0.0, 0.0, 1.5], [0.0, 0.0, 3.0]])
    raw = (20.0, 0.007, -0.09, 0.0, 0.0, 0.0)
    for state, feasible in ((raw, False), (at_rest(raw), True)):
        problem = PlanningProblem(path=path, road=road, ego=FrenetState(*state),
                                  desired_speed=0.0)
        ev = planner.evaluate(problem, stay, {}, obstacle_table(problem.obstacles.poses,
                                                                problem.obstacles.dims))
        assert (ev.feasible().size == 2) is feasible


def test_the_road_behind_the_start_is_as_wide_as_at_the_start():
    from l2s.core.geometry import reference_path

    x = np.linspace(-30.0, 60.0, 181)
    path = reference_path(np.column_stack([x, np.zeros_like(x)]), smoothing_m=0.0)
    left = np.where(path.s < 30.0, 0.0, 3.0)          # the mapped road begins at s = 30
    road = open_behind(path, RoadBounds(left, -left), 31.0)
    behind = path.s < 31.0
    assert np.all(road.d_left[behind] == 3.0) and np.all(road.d_right[behind] == -3.0)
    assert np.array_equal(road.d_left[~behind], left[~behind])


# ------------------------------------------------------------------ CommonRoad drives
def _straight_file(tmp_path, v0: float, goal_x: tuple[float, float], steps: int,
                   velocity=None):
    cr, pps = base_file(tmp_path)
    pid = sorted(pps.planning_problem_dict)[0]
    pps.planning_problem_dict[pid].initial_state = initial_state(5.0, 0.0, v0)
    set_goal(pps, [goal_state(0, steps, rect(goal_x[0], goal_x[1], -1.5, 1.5),
                              velocity=velocity)])
    return load_commonroad(write(tmp_path, cr, pps))


@pytest.mark.parametrize("setting", ["B800", "B125"])
def test_a_standstill_start_reaches_a_goal_50_m_ahead(tmp_path, setting):
    sc = _straight_file(tmp_path, 0.0, (55.0, 65.0), 150)
    ep = run_episode(sc, EpisodeConfig(setting), Planner())
    assert ep.outcome == "success", (ep.outcome, ep.reason, len(ep.cycles))
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))
    assert sum(c["fallback"] != "none" for c in ep.cycles) == 0


def test_a_30_m_s_highway_start_keeps_its_lane_and_speed(tmp_path):
    """The road is 210 m long (its end enters the horizon after about 4 s); the speed grid
    of B800 in the domain [0, 37.5] m/s has 29.2 m/s as its point nearest 30."""
    sc = _straight_file(tmp_path, 30.0, (150.0, 190.0), 80)
    ep = run_episode(sc, EpisodeConfig("B800"), Planner())
    assert ep.outcome == "success", (ep.outcome, ep.reason, len(ep.cycles))
    y = np.array([r["y"] for r in ep.ego_log])
    v = np.array([r["v"] for r in ep.ego_log if r["t"] <= 4.0])
    assert np.abs(y).max() < 0.5                     # the lane is 3.5 m wide, centred on y=0
    assert v.min() > 29.0 and v.max() < 30.5
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))
    assert sum(c["fallback"] != "none" for c in ep.cycles) == 0


def test_generated_scenarios_keep_the_paper_domain():
    from l2s.sim.generator import generate_scenario

    ep = Episode(generate_scenario("test", 0, 4), EpisodeConfig("B800"))
    assert ep.problem().domain == PAPER_DOMAIN
    # and a proposal moved only where the car's steering rate asks (docs/world_model.md)
    assert Episode(generate_scenario("test", 0, 4), EpisodeConfig("RL2")
                   ).planner.config.proposal_reach == STEERING_ONLY_REACH


def test_on_commonroad_files_uniform_settings_get_the_scene_domain_rl_settings_the_papers(
        tmp_path):
    """The shipped agent and its first fallback stay in the domain it was trained in (issue
    12's training on real scenes is what moves them); the scene's domain is their second."""
    sc = _straight_file(tmp_path, 30.0, (150.0, 190.0), 80)
    assert Episode(sc, EpisodeConfig("B800")).problem().domain.high[1] == pytest.approx(37.5)
    scene = Episode(sc, EpisodeConfig("B800")).problem().domain
    assert Episode(sc, EpisodeConfig("B800")).problem().fallback_domain is None
    for setting in ("RL", "RL2", "RLA"):
        problem = Episode(sc, EpisodeConfig(setting)).problem()
        assert problem.domain == PAPER_DOMAIN
        assert problem.fallback_domain == scene          # their second fallback
        # and the proposal is moved within the car's reach (docs/commonroad.md), the
        # config's own reach where it has one
        assert Episode(sc, EpisodeConfig(setting)).planner.config.proposal_reach == \
            ProposalReach()
    own = PlannerConfig(proposal_reach=ProposalReach(accel=1.0))
    assert Episode(sc, EpisodeConfig("RL2", planner=own)).planner.config.proposal_reach == \
        own.proposal_reach


def test_an_agent_trained_in_the_scene_domain_proposes_there_without_a_second_fallback(
        tmp_path):
    """agent_domain "scene" (an agent trained on real files): the scene's domain is the
    agent's and its fallback's; the same as the paper agent's problem turned by for_agent
    (what the planner service does with the goal message's agent_domain)."""
    from l2s.planner.problem import ProblemError

    sc = _straight_file(tmp_path, 30.0, (150.0, 190.0), 80)
    scene = Episode(sc, EpisodeConfig("B800")).problem().domain
    for setting in ("RL", "RL2", "RLA"):
        ep = Episode(sc, EpisodeConfig(setting, agent_domain="scene"))
        problem = ep.problem()
        assert problem.domain == scene and problem.fallback_domain is None
        turned = ep.problem(for_agent=False).for_agent("scene")
        assert (turned.domain, turned.fallback_domain) == (scene, None)
        assert ep.problem(for_agent=False).for_agent("paper").domain == PAPER_DOMAIN
    # uniform settings and generated scenarios have no agent, so nothing turns
    b800 = Episode(sc, EpisodeConfig("B800", agent_domain="scene")).problem()
    assert b800.domain == scene and b800.fallback_domain is None
    with pytest.raises(ProblemError, match="agent_domain must be one of"):
        b800.for_agent("lane")
    with pytest.raises(ValueError, match="agent_domain must be one of"):
        EpisodeConfig("RL2", agent_domain="lane").validate()


# ------------------------------------------------------------------ where a run ends
def _classes(problem, goals, planner=None):
    from l2s.planner.collision import obstacle_table

    planner = planner or Planner()
    ev = planner.evaluate(problem, np.asarray(goals, float), {},
                          obstacle_table(problem.obstacles.poses, problem.obstacles.dims))
    return ev.classes


def test_a_candidates_road_checks_end_at_its_arrival_its_limits_do_not():
    """At 10 m/s, 20 m before Gamma's end, a 3 s keep-speed candidate leaves the grid
    (invalid). With the goal box ahead of the end it arrives first and is feasible; a box it
    enters too slowly, too early or not at all does not help. A candidate that swerves
    after arriving still breaks the car's limits."""
    from l2s.core.outcomes import FEASIBLE, INVALID, KINEMATIC
    from l2s.planner.problem import Arrival

    path, road = _straight(100.0)
    ego = FrenetState(s=path.s_max - 20.0, s_dot=10.0)
    keep = [[0.0, 10.0, 1.5]]
    s_goal = ego.s + 12.0
    cases = [(None, INVALID),
             (Arrival(s_goal, s_goal + 5.0, -1.0, 1.0, 0.0, 5.0, 5.0, 15.0), FEASIBLE),
             (Arrival(s_goal, s_goal + 5.0, -1.0, 1.0, 0.0, 5.0, 12.0, 15.0), INVALID),
             (Arrival(s_goal, s_goal + 5.0, -1.0, 1.0, 2.5, 5.0, 5.0, 15.0), INVALID),
             (Arrival(s_goal, s_goal + 5.0, 1.0, 2.0, 0.0, 5.0, 5.0, 15.0), INVALID)]
    for arrival, expected in cases:
        problem = PlanningProblem(path=path, road=road, ego=ego, desired_speed=10.0,
                                  arrival=arrival)
        assert _classes(problem, keep)[0] == expected, arrival
    early = Arrival(ego.s, ego.s + 5.0, -5.0, 5.0, 0.0, 5.0, 0.0, 15.0)   # at once
    problem = PlanningProblem(path=path, road=road, ego=ego, desired_speed=10.0, arrival=early)
    assert list(_classes(problem, [[0.0, 10.0, 1.5], [3.0, 10.0, 0.3]])) == [FEASIBLE,
                                                                          KINEMATIC]


def test_a_plan_that_reaches_the_goal_box_beats_a_cheaper_one_that_does_not():
    """A box 25-30 m ahead within 2 s at 10 m/s, a desired 10 m/s: keeping the speed is the
    cheapest plan and is 20 m on at 2 s; speeding up costs more and arrives. With the box
    a faster plan is chosen, without it the cheapest; a box no candidate reaches leaves the
    cheapest. The flag is the check kernel's and agrees with the candidates' own states."""
    from l2s.core.outcomes import FEASIBLE
    from l2s.planner.buffers import D, S, V
    from l2s.planner.collision import obstacle_table
    from l2s.planner.problem import Arrival

    path, road = _straight(200.0)
    ego = FrenetState(s=10.0, s_dot=10.0)
    goals = np.array([[0.0, 10.0, 1.5], [0.0, 15.0, 1.5], [0.0, 12.0, 1.5]])
    box = Arrival(ego.s + 25.0, ego.s + 30.0, -1.0, 1.0, 0.0, 2.0, 0.0, 30.0)
    far = Arrival(ego.s + 60.0, ego.s + 65.0, -1.0, 1.0, 0.0, 2.0, 0.0, 30.0)
    chosen = {}
    for name, arrival in (("none", None), ("box", box), ("far", far)):
        problem = PlanningProblem(path=path, road=road, ego=ego, desired_speed=10.0,
                                  arrival=arrival)
        planner = Planner()
        table = obstacle_table(problem.obstacles.poses, problem.obstacles.dims)
        ev = planner.evaluate(problem, goals, {}, table)
        assert (ev.classes == FEASIBLE).all()
        chosen[name] = planner._select(problem, ev, {}, table)[0]
        if arrival is None:
            assert ev.arrives is None
            continue
        t = planner.t[:-1]        # a step before the horizon's last (checks.check)
        s, d, v = (ev.states[k][:, :-1] for k in (S, D, V))
        inside = ((s >= arrival.s_lo) & (s <= arrival.s_hi) & (d >= arrival.d_lo)
                  & (d <= arrival.d_hi) & (v >= arrival.v_lo) & (v <= arrival.v_hi)
                  & (t <= arrival.t_hi)).any(axis=1)
        assert list(ev.arrives) == list(inside)
        assert inside.any() == (name == "box")
    cheapest = 0                 # the desired speed kept: no speed and no jerk cost
    assert chosen["none"] == cheapest and chosen["far"] == cheapest
    assert chosen["box"] in (1, 2)
    # the whole cycle: B800's grid has plans that arrive, and the one chosen does
    for arrival, arrives in ((None, False), (box, True)):
        problem = PlanningProblem(path=path, road=road, ego=ego, desired_speed=10.0,
                                  arrival=arrival)
        traj = Planner().plan(problem, "B800").trajectory
        reached = (traj["s"] >= box.s_lo) & (traj["s"] <= box.s_hi) & (traj["t"] <= box.t_hi)
        assert reached.any() == arrives


def test_the_arrival_box_lies_inside_the_goal_and_a_time_only_goal_has_none():
    from l2s.sim.envelope import ARRIVAL_MARGIN_S, goal_arrival
    from l2s.sim.scenario import Goal

    goal = Goal(s_lo=40.0, s_hi=50.0, d_lo=-1.5, d_hi=1.5, t_lo=2.0, t_hi=3.1)
    a = goal_arrival(goal, True, (5.0, 15.0), 1.0)
    assert (a.s_lo, a.s_hi) == (40.0 + ARRIVAL_MARGIN_S, 50.0 - ARRIVAL_MARGIN_S)
    assert (a.t_lo, a.t_hi) == pytest.approx((1.0, 2.1))
    assert goal.d_lo < a.d_lo < a.d_hi < goal.d_hi and 5.0 < a.v_lo < a.v_hi < 15.0
    short = goal_arrival(Goal(40.0, 41.0, -1.0, 1.0, 0.0, 1.0), True, None, 0.0)
    assert (short.s_lo, short.s_hi) == (40.25, 40.75)       # at most a quarter each side
    assert goal_arrival(goal, False, None, 0.0) is None


def test_an_arrival_box_with_a_heading_counts_only_plans_that_fit_it():
    """The straight road runs along +x, so every plan's heading is 0 where it enters the
    box: a heading interval around 0 (also written around 2 pi: the angle wraps) leaves the
    arrivals as they are, one 0.5 rad away (ZAM_Merge-1_1's goal asks the car to be
    straight in its lane) lets none arrive. goal_arrival takes the goal state's interval
    less its margin; a full circle (or a reversed interval) does not bind."""
    from l2s.planner.collision import obstacle_table
    from l2s.planner.problem import UNBOUNDED, Arrival
    from l2s.sim.envelope import ARRIVAL_MARGIN_YAW, goal_arrival
    from l2s.sim.scenario import Goal

    path, road = _straight(200.0)
    ego = FrenetState(s=10.0, s_dot=10.0)
    goals = np.array([[0.0, 10.0, 1.5], [0.0, 15.0, 1.5], [0.0, 12.0, 1.5]])
    arrives = {}
    for name, mid, half in (("none", 0.0, UNBOUNDED), ("fits", 0.0, 0.1),
                            ("wrapped", 2.0 * np.pi, 0.1), ("turned", 0.5, 0.2)):
        box = Arrival(35.0, 40.0, -1.0, 1.0, 0.0, 2.0, 0.0, 30.0, mid, half)
        problem = PlanningProblem(path=path, road=road, ego=ego, desired_speed=10.0,
                                  arrival=box)
        planner = Planner()
        ev = planner.evaluate(problem, goals, {},
                              obstacle_table(problem.obstacles.poses, problem.obstacles.dims))
        arrives[name] = list(ev.arrives)
    assert any(arrives["none"]) and not all(arrives["none"])
    assert arrives["fits"] == arrives["wrapped"] == arrives["none"]
    assert not any(arrives["turned"])
    goal = Goal(s_lo=40.0, s_hi=50.0, d_lo=-1.5, d_hi=1.5, t_lo=0.0, t_hi=3.0)
    a = goal_arrival(goal, True, None, 0.0, (-0.2, 0.4))
    assert a.yaw_mid == pytest.approx(0.1)
    assert a.yaw_half == pytest.approx(0.3 - ARRIVAL_MARGIN_YAW)
    assert goal_arrival(goal, True, None, 0.0).yaw_half == UNBOUNDED
    assert goal_arrival(goal, True, None, 0.0, (-np.pi, np.pi)).yaw_half == UNBOUNDED
    assert goal_arrival(goal, True, None, 0.0, (0.4, -0.2)).yaw_half == UNBOUNDED   # reversed


@pytest.mark.parametrize("values, match", [
    ([1.0, 0.0, 0, 0, 0, 1, 0, 1, 0, 1], "arrival.s_lo must be <= arrival.s_hi"),
    ([0.0, 1.0, 0, 0, 0, 1, 0, float("nan"), 0, 1], "arrival.v_hi must be finite"),
    ([0.0, 1.0, 0, 0, 0, 1, 0, 1, 0, -0.1], "arrival.yaw_half must be >= 0"),
    ([0.0, 1.0, 0, 0, 0, 1, 0, 1], "arrival must have 10 values")])
def test_a_bad_arrival_is_refused_naming_the_field(values, match):
    from l2s.planner.problem import Arrival, ProblemError

    with pytest.raises(ProblemError, match=match):
        Arrival.from_array(values)


def test_a_margin_never_asks_more_than_the_start_offers():
    """A margin-grown footprint already 5 cm beyond the road edge at the start (the car's own
    is 10 cm inside): without slack every candidate fails the boundary check; with the
    CommonRoad planner's slack (the margin) keeping the lane is feasible, moving further
    out is not, and a start beyond the margin still fails."""
    from dataclasses import replace

    from l2s.core.outcomes import BOUNDARY, FEASIBLE
    from l2s.sim.ks_model import TRACKING_MARGIN

    path, road = _straight(100.0)
    base = PlannerConfig()
    hw = base.vehicle.half_width
    strict, slack = Planner(base), Planner(replace(base, start_boundary_slack=TRACKING_MARGIN))
    edge = -1.75 + hw - 0.05                       # the footprint's side 5 cm over the edge
    goals = [[edge, 10.0, 1.5], [edge - 0.1, 10.0, 1.5]]
    problem = PlanningProblem(path=path, road=road, ego=FrenetState(s=20.0, s_dot=10.0, d=edge),
                              desired_speed=10.0)
    assert list(_classes(problem, goals, strict)) == [BOUNDARY, BOUNDARY]
    assert list(_classes(problem, goals, slack)) == [FEASIBLE, BOUNDARY]
    far = edge - TRACKING_MARGIN
    problem = PlanningProblem(path=path, road=road, ego=FrenetState(s=20.0, s_dot=10.0, d=far),
                              desired_speed=10.0)
    assert _classes(problem, [[far, 10.0, 1.5]], slack)[0] == BOUNDARY


def test_a_goal_at_the_end_of_the_map_is_entered_at_its_velocity(tmp_path, monkeypatch):
    """The goal region ends 10 m before the road does and asks for 10-15 m/s: a plan that
    must still be on the road 3 s later cannot be that fast there. With the arrival box the
    run succeeds by CommonRoad's goal test, with the paper's taus as with the scene grid's
    longer ones; without it (patched out) the paper's taus do not (the longer ones can brake
    later and still make it)."""
    import l2s.sim.episode as episode_module

    sc = _straight_file(tmp_path, 12.0, (185.0, 200.0), 200, velocity=(10.0, 15.0))
    paper_taus = PlannerConfig(scene_grid_tau_max=1.5)
    for planner in (Planner(), Planner(paper_taus)):
        ep = run_episode(sc, EpisodeConfig("B800"), planner)
        assert ep.outcome == "success", (ep.outcome, ep.reason, len(ep.cycles))
        assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))
    monkeypatch.setattr(episode_module, "goal_arrival", lambda *a: None)
    ep = run_episode(sc, EpisodeConfig("B800"), Planner(paper_taus))
    assert ep.planner.config.scene_grid_tau_max == 1.5
    assert ep.outcome != "success"



def test_the_fallback_tries_the_second_domain_only_where_the_first_has_nothing():
    """A 30 m/s highway start: the paper's domain (speeds to 15 m/s) has no feasible
    candidate, so RL's proposal and the first fallback fail; the scene's domain, tried
    second, has one (1600 fallback candidates). Where the first fallback succeeds the
    second is never evaluated."""
    from l2s.planner.scenes import BENCH_GOAL

    path, road = _straight(400.0)
    ego = FrenetState(s=20.0, s_dot=30.0)
    scene = scenario_domain(path, road, ego.s, ego.d, (30.0, 30.0, 30.0), 0.9)
    fast = PlanningProblem(path=path, road=road, ego=ego, desired_speed=30.0,
                           fallback_domain=scene)
    res = Planner().plan(fast, "RL", list(BENCH_GOAL))
    assert res.stats.fallback == "uniform" and res.stats.fallback_candidates == 1600
    assert res.stats.chosen_goal[1] > 25.0
    alone = Planner().plan(PlanningProblem(path=path, road=road, ego=ego, desired_speed=30.0),
                           "RL", list(BENCH_GOAL))
    assert alone.stats.fallback == "brake"
    slow = PlanningProblem(path=path, road=road, ego=FrenetState(s=20.0, s_dot=10.0),
                           desired_speed=10.0, fallback_domain=scene)
    res = Planner().plan(slow, "RL", [4.9, 0.0, 0.3])          # a proposal that fails
    assert res.stats.fallback == "uniform" and res.stats.fallback_candidates == 800


# ------------------------------------------------------------------ holding the last plan
def _walled_after(ep: Episode, cycles: int):
    """Plan `cycles` cycles normally, then hand the episode the planner's "nothing
    feasible" answer (its braking plan, flagged `brake`) until the run ends."""
    for _ in range(cycles):
        ep.run_cycle()
    n = 0
    while not ep.done:
        res = ep.planner.plan(ep.problem(), ep.config.setting, None, ep.rng)
        res.stats.fallback = "brake"
        ep.apply(res)
        n += 1
    return n


def test_a_cycle_with_nothing_feasible_holds_the_last_plan_for_a_second(tmp_path):
    """On a CommonRoad file a cycle whose planner finds nothing executes the rest of the
    last plan (flagged `held`, counted as a fallback cycle); after HOLD_CYCLES held cycles
    in a row the next one ends the run in a planner failure."""
    from l2s.sim.episode import HELD, HOLD_CYCLES

    sc = _straight_file(tmp_path, 10.0, (180.0, 190.0), 150)
    ep = Episode(sc, EpisodeConfig("B800"))
    plans = []
    ep.run_cycle()
    plans.append(dict(ep._plan))
    s_before = ep.frenet[0]
    n = _walled_after(ep, 0)
    assert ep.outcome == "planner_failure" and n == HOLD_CYCLES + 1
    assert [c["fallback"] for c in ep.cycles[1:]] == [HELD] * HOLD_CYCLES + ["brake"]
    assert ep.summary()["fallback_cycles"] == HOLD_CYCLES + 1
    # the held cycles drove on along the plan (10 m/s for 1 s), not the braking answer
    held_s = plans[0]["s"][1 + HOLD_CYCLES]
    assert ep.frenet[0] == pytest.approx(held_s, abs=0.3) and ep.frenet[0] > s_before + 9.0


def test_holding_ends_when_the_planner_finds_a_plan_again_and_is_off_for_generated_runs(
        tmp_path):
    sc = _straight_file(tmp_path, 10.0, (180.0, 190.0), 150)
    ep = Episode(sc, EpisodeConfig("B800"))
    ep.run_cycle()
    for _ in range(3):
        res = ep.planner.plan(ep.problem(), "B800", None, ep.rng)
        res.stats.fallback = "brake"
        ep.apply(res)
    ep.run_cycle()                                   # found one: the count starts again
    assert ep.cycles[-1]["fallback"] == "none" and ep._held == 0
    off = Episode(sc, EpisodeConfig("B800", hold_cycles=0))
    assert _walled_after(off, 1) == 1 and off.outcome == "planner_failure"
    from l2s.sim.generator import generate_scenario

    gen = Episode(generate_scenario("test", 0, 4), EpisodeConfig("B800"))
    assert _walled_after(gen, 1) == 1 and gen.outcome == "planner_failure"
    with pytest.raises(ValueError, match="hold_cycles"):
        EpisodeConfig("B800", hold_cycles=30).validate()


@pytest.mark.parametrize("shift, turn, holds", [(0.0, 0.0, True), (0.03, 0.0, True),
                                                (0.1, 0.0, False), (0.0, 0.005, True),
                                                (0.0, 0.02, False), (0.0, 0.05, False)])
def test_a_plan_is_held_only_while_the_car_is_on_it(tmp_path, shift, turn, holds):
    """A car that has slid off its last plan (0.1 m), or whose heading lags it so far that
    its front corner stands more than HOLD_MAX_OFFSET away (0.02 rad turns the footprint
    about its centre: the rear axle moves 3 cm and the corner 3.76 m from it 7.5 cm more),
    does not hold it: the plan's checks assumed a car on it."""
    sc = _straight_file(tmp_path, 10.0, (180.0, 190.0), 150)
    ep = Episode(sc, EpisodeConfig("B800"))
    ep.run_cycle()
    ep.cart = {**ep.cart, "y": ep.cart["y"] + shift, "psi": ep.cart["psi"] + turn}
    res = ep.planner.plan(ep.problem(), "B800", None, ep.rng)
    res.stats.fallback = "brake"
    ep.apply(res)
    assert (ep.outcome is None and ep.cycles[-1]["fallback"] == "held") is holds
    assert (ep.outcome == "planner_failure") is not holds
