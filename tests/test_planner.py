import copy
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from l2s.core.action import PAPER_DOMAIN, ActionDomain, ActionError
from l2s.core.boxes import box_corners, sat_overlap
from l2s.core import outcomes
from l2s.core.geometry import (ROAD_WIDE_CELLS, SPREAD_WINDOW_M, RoadBounds, arc_polyline,
                               poses_along, reference_path, straight_polyline)
from l2s.core.outcomes import CANDIDATE_CLASSES
from l2s.core.vehicle import Vehicle
from l2s.planner.buffers import COS, D, FIELDS, S, SIN, X, Y, Scratch
from l2s.planner.collision import obstacle_table
from l2s.planner.checks import (ESTIMATE_MAX_BEND, ESTIMATE_MAX_SPREAD, corner_on_circle,
                                footprint_clears)
from l2s.planner.config import PlannerConfig, ProposalReach
from l2s.planner.generation import quintic_coefficients, trajectory
from l2s.planner.planner import Planner
from l2s.planner.problem import FrenetState, Obstacles, PlanningProblem, ProblemError
from l2s.planner.sampling import (distinct_goals, reachable_speeds, sample_goals,
                                  steerable_offsets, uniform_goals, within_reach)
from l2s.planner.scenes import SCENES, scene
from l2s.sim.ks_model import planning_config, planning_vehicle

T = np.arange(31) * 0.1
# the point model (the centre is planned) and CommonRoad's KS model (the rear axle, b behind)
NO_SLIP_OFFSETS = [0.0, 1.4227]


def planner_for(offset: float) -> Planner:
    return Planner(PlannerConfig(vehicle=replace(Vehicle(), no_slip_offset=offset)))


def problem(length=200.0, ego=FrenetState(s=10.0, s_dot=10.0), bounds=(5.25, -1.75),
            obstacles=(), path=None):
    path = path or reference_path(straight_polyline(length))
    road = RoadBounds.constant(path, *bounds)
    if obstacles:
        poses = np.stack([poses_along(path, s + v * T, d) for s, d, v in obstacles])
        obs = Obstacles(poses, np.tile([4.5, 1.8], (len(obstacles), 1)))
    else:
        obs = Obstacles()
    return PlanningProblem(path=path, road=road, ego=ego, obstacles=obs, desired_speed=10.0)


def classify_one(prob, goal):
    planner = Planner()
    timer = {}
    ev = planner.evaluate(prob, np.array([goal], float), timer,
                          obstacle_table(prob.obstacles.poses, prob.obstacles.dims))
    return CANDIDATE_CLASSES[ev.classes[0]]


@pytest.mark.parametrize("case, goal, expected", [
    (dict(), (0.0, 10.0, 1.5), "feasible"),
    (dict(length=10.0, ego=FrenetState(s=10.0, s_dot=12.0)), (0.0, 12.0, 1.5), "invalid"),
    (dict(), (0.0, 15.0, 0.3), "kinematic"),
    (dict(), (3.5, 10.0, 0.3), "kinematic"),
    (dict(bounds=(1.0, -1.0)), (-0.6, 10.0, 1.5), "boundary"),
    (dict(obstacles=[(30.0, 0.0, 0.0)]), (0.0, 10.0, 1.5), "obstacle"),
    (dict(obstacles=[(16.0, 0.0, 10.0)]), (0.0, 10.0, 1.5), "feasible"),   # same speed, 1.5 m gap
    (dict(obstacles=[(17.0, 0.0, 5.0)]), (0.0, 10.0, 1.5), "obstacle"),    # slower car ahead
])
def test_hand_built_case_lands_in_its_class(case, goal, expected):
    assert classify_one(problem(**case), goal) == expected


def test_class_order_first_failing_check_wins():
    # kinematically infeasible AND colliding -> kinematic
    prob = problem(obstacles=[(30.0, 0.0, 0.0)])
    assert classify_one(prob, (0.0, 15.0, 0.3)) == "kinematic"


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("setting", ["B800", "B125", "RL2", "random"])
def test_every_candidate_gets_exactly_one_class(name, setting):
    res = Planner().plan(scene(name), setting, (1.0, 9.0, 1.2))
    assert res.classes.shape == (res.stats.candidates,)
    assert set(np.unique(res.classes)) <= set(range(len(CANDIDATE_CLASSES)))
    assert sum(res.stats.counts.values()) == res.stats.candidates


@pytest.mark.parametrize("offset", NO_SLIP_OFFSETS)
def test_obstacle_screen_agrees_with_pairwise_sat(offset):
    prob = scene("straight4")
    planner = planner_for(offset)
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    ev = planner.evaluate(prob, np.array(Planner().plan(prob, "B800").goals), {}, obs_t)
    b, v = ev.states, planner.config.vehicle
    hit = sat_overlap(b[X][:, :, None], b[Y][:, :, None], b[COS][:, :, None], b[SIN][:, :, None],
                      v.half_length, v.half_width,
                      obs_t[None, :, :, 0].transpose(0, 2, 1), obs_t[None, :, :, 1].transpose(0, 2, 1),
                      obs_t[None, :, :, 2].transpose(0, 2, 1), obs_t[None, :, :, 3].transpose(0, 2, 1),
                      obs_t[None, :, :, 4].transpose(0, 2, 1), obs_t[None, :, :, 5].transpose(0, 2, 1)
                      ).any(axis=(1, 2))
    earlier = np.isin(ev.classes, [outcomes.INVALID, outcomes.KINEMATIC, outcomes.BOUNDARY])
    assert np.array_equal((ev.classes == outcomes.OBSTACLE), hit & ~earlier)
    assert hit.sum() > 10


def _corner_entry_polyline() -> np.ndarray:
    """20 m straight, then a 12 m-radius left turn: the curvature under a front corner is
    not the planned point's (where a constant-curvature corner model was 0.3 m off)."""
    straight = straight_polyline(20.0, step=1.0)
    arc = arc_polyline(12.0, 25.0, origin=(20.0, 0.0))
    return np.vstack([straight, arc[1:]])


@pytest.mark.parametrize("shape", ["arc", "corner_entry"])
@pytest.mark.parametrize("offset", NO_SLIP_OFFSETS)
def test_boundary_check_agrees_with_exact_corner_projection(offset, shape):
    """The check's corners against corners projected by `to_curvilinear`. At the corner
    entry (the KS rear axle 4 m before a 12 m-radius turn, a 4 m road) a constant-curvature
    corner model, without the projection, misjudged 7 of the 45 candidates it considered."""
    if shape == "arc":
        path = reference_path(arc_polyline(60.0, 150.0))
        ego, left, right = FrenetState(s=10.0, s_dot=10.0), 3.0, -1.75
    else:
        path = reference_path(_corner_entry_polyline())
        ego, left, right = FrenetState(s=16.0, s_dot=5.0), 2.0, -2.0
    road = RoadBounds(np.full(path.s.shape, left), np.full(path.s.shape, right))
    prob = replace(problem(path=path, ego=ego), road=road)
    planner = planner_for(offset)
    goals = np.array(planner.plan(prob, "B800").goals)
    ev = planner.evaluate(prob, goals, {}, obstacle_table(prob.obstacles.poses, prob.obstacles.dims))
    b, v = ev.states, planner.config.vehicle
    corners = box_corners(b[X], b[Y], b[COS], b[SIN], v.half_length, v.half_width)
    s, d = path.to_curvilinear(corners[..., 0], corners[..., 1])
    lo, hi = road.at(path, s)
    lo, hi = hi, lo                                   # at() gives (left, right)
    exact = ((d > hi) | (d < lo)).any(axis=(1, 2))
    cls = ev.classes
    considered = ~np.isin(cls, [outcomes.INVALID, outcomes.KINEMATIC])
    ours = cls == outcomes.BOUNDARY
    disagree = (ours != exact) & considered
    # corners projected exactly: disagreements only within micrometres of the boundary
    margin = np.minimum(np.abs(d - hi), np.abs(d - lo)).min(axis=(1, 2))
    assert np.all(margin[disagree] < 1e-6), (disagree.sum(), margin[disagree].max())
    assert considered.sum() > 40 and ours.sum() >= 5


def _breaks_limits_by_hand(tr: dict, vehicle: Vehicle, min_speed: float, dt: float) -> bool:
    """The car's limits (checks.py's docstring) over a whole trajectory, in numpy."""
    tol = 1 + 1e-9
    a_max, v, a, a_lat, k = vehicle.a_max * tol, tr["v"], tr["a"], tr["a_lat"], tr["kappa"]
    drive = np.where(v <= vehicle.v_switch, a_max, a_max * vehicle.v_switch / np.maximum(v, 1e-12))
    moving = v >= min_speed
    kd = np.abs(np.diff(k)) / dt
    kd_bad = (kd > vehicle.kappa_dot_max * tol) & moving[1:] & moving[:-1]
    return bool((a > drive).any() or (a < -a_max).any()
                or (a * a + a_lat * a_lat > a_max * a_max).any()
                or (tr["s_dot"] < -1e-3).any()
                or (moving & ((np.abs(k) > vehicle.kappa_max * tol)
                              | (np.abs(k * v) > vehicle.yaw_rate_max * tol))).any()
                or kd_bad.any() or (moving[0] and kd[0] > vehicle.kappa_dot_max * tol))


@pytest.mark.parametrize("speed", [6.0, 12.0])
def test_generation_stops_a_candidate_at_its_first_broken_limit_and_the_class_stays(speed):
    """The kinematic verdict taken during generation, against every candidate's whole
    trajectory checked by hand; the steps it no longer works out keep the exact position."""
    path = reference_path(_corner_entry_polyline())
    prob = replace(problem(path=path, ego=FrenetState(s=14.0, s_dot=speed)),
                   road=RoadBounds(np.full(path.s.shape, 2.0), np.full(path.s.shape, -2.0)))
    planner = Planner()
    goals = np.array(planner.plan(prob, "B800").goals)
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    ev = planner.evaluate(prob, goals, {}, obs_t)
    cfg = planner.config
    by_hand = np.array([_breaks_limits_by_hand(trajectory(path, prob.ego.as_tuple(), g, planner.t),
                                               cfg.vehicle, cfg.min_speed_for_curvature, cfg.dt)
                        for g in goals])
    decided = ev.classes != outcomes.INVALID
    assert np.array_equal((ev.classes == outcomes.KINEMATIC)[decided], by_hand[decided])
    assert 100 < by_hand.sum() < len(goals)
    x, y = path.to_cartesian(ev.states[S], ev.states[D])
    assert np.allclose(ev.states[X], x, atol=1e-9) and np.allclose(ev.states[Y], y, atol=1e-9)


def _turning_gamma(radius: float, left: bool):
    """Gamma running straight for 22 m, then turning at a constant radius: the curvature
    steps up at once, a junction's corner at its sharpest."""
    turn = arc_polyline(radius, 30.0, origin=(22.0, 0.0), left=left)
    return reference_path(np.vstack([straight_polyline(22.0, step=1.0), turn[1:]]))


def _frame(path, s: float) -> tuple[float, float, float]:
    """Gamma's curvature, curvature spread and heading at s."""
    fr = path.frame_at(np.array([s]))
    i, f = path.locate(np.array([s]))
    return (float(fr["kappa"][0]), float(path.lerp(path.table[7], i, f)[0]),
            float(fr["theta"][0]))


def _corner_xy(path, s: float, d: float, heading: float, lon: float, lat: float):
    """The point `lon` ahead and `lat` left of the planned point (s, d) heading `heading`."""
    x0, y0 = path.to_cartesian(np.array([s]), np.array([d]))
    return (x0[0] + lon * np.cos(heading) - lat * np.sin(heading),
            y0[0] + lon * np.sin(heading) + lat * np.cos(heading))


@settings(max_examples=300, deadline=None)
@given(radius=st.floats(8.0, 300.0), left=st.booleans(), s=st.floats(10.0, 34.0),
       d=st.floats(-2.5, 2.5), rel=st.floats(-0.3, 0.3), lon=st.floats(-4.6, 4.6),
       lat=st.floats(-1.3, 1.3))
def test_the_quick_accept_bounds_hold_where_gamma_turns_into_a_corner(radius, left, s, d, rel,
                                                                     lon, lat):
    """A footprint corner placed on the circle osculating Gamma at the planned point: the
    exact projection lies within the bounds `corner_on_circle` gives (the road check skips
    the projection of a corner that clears the road by more than them), on a Gamma that
    turns at once into a radius from 8 m (`_turning_gamma`)."""
    path = _turning_gamma(radius, left)
    kr, spread, theta = _frame(path, s)
    along = lon * np.cos(rel) - lat * np.sin(rel)
    perp = lon * np.sin(rel) + lat * np.cos(rel)
    s_q, d_q, e_arc, e_lat = corner_on_circle(s, d, kr, spread, along, perp, SPREAD_WINDOW_M)
    if e_arc > 1e299:
        return                                      # not bounded: the check projects it
    px, py = _corner_xy(path, s, d, theta + rel, lon, lat)
    s_x, d_x = path.to_curvilinear(np.array([px]), np.array([py]), s_hint=np.array([s_q]))
    assert abs(s_x[0] - s_q) <= e_arc and abs(d_x[0] - d_q) <= e_lat


@settings(max_examples=300, deadline=None)
@given(radius=st.floats(8.0, 300.0), left=st.booleans(), s=st.floats(10.0, 34.0),
       d=st.floats(-1.5, 1.5), rel=st.floats(-0.4, 0.4), width=st.floats(1.6, 4.0),
       narrow_at=st.floats(5.0, 45.0))
def test_a_footprint_the_quick_test_clears_has_every_corner_inside(radius, left, s, d, rel, width,
                                                                   narrow_at):
    """`footprint_clears` (the road check skips the corners of a step it clears): every
    corner of the KS footprint, placed as the check would place it (projected exactly where
    the road bends or its curvature changes, the second-order estimate elsewhere), then lies
    inside the road. The road narrows by 1 m on both sides at `narrow_at`, inside or outside
    the footprint's reach."""
    path = _turning_gamma(radius, left)
    half = np.where(path.s < narrow_at, width + 1.0, width)
    road = RoadBounds(half, -half)
    veh = planning_vehicle()
    kr, spread, theta = _frame(path, s)
    lon_max = abs(veh.no_slip_offset) + veh.half_length
    reach = lon_max + veh.half_width
    exact = abs(kr) * reach > ESTIMATE_MAX_BEND or spread * reach ** 2 > ESTIMATE_MAX_SPREAD
    cr, sr = np.cos(rel), np.sin(rel)
    if not footprint_clears(road.table, path.s_min, 1.0 / path.ds, road.table.shape[1] - 1,
                            (ROAD_WIDE_CELLS - 1) * path.ds, s, d, 1.0 - kr * d, kr, spread,
                            cr, sr, lon_max, veh.half_width, exact, SPREAD_WINDOW_M):
        return
    for lon in (veh.no_slip_offset + veh.half_length, veh.no_slip_offset - veh.half_length):
        for lat in (veh.half_width, -veh.half_width):
            along, dl = lon * cr - lat * sr, d + lon * sr + lat * cr
            if exact:
                px, py = _corner_xy(path, s, d, theta + rel, lon, lat)
                s_c, d_c = path.to_curvilinear(np.array([px]), np.array([py]),
                                               s_hint=np.array([s]))
            else:
                s_c = np.array([s + along / (1.0 - kr * d)])
                d_c = np.array([dl - kr * along ** 2 / (2.0 * (1.0 - kr * dl))])
            lo, hi = road.at(path, s_c)
            assert hi[0] < d_c[0] < lo[0]


def test_the_footprint_stands_no_slip_offset_ahead_of_the_planned_point():
    prob = scene("straight4")
    point, rear = Planner(), planner_for(1.4227)
    goals = np.array(point.plan(prob, "B125").goals)
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    a = point.evaluate(prob, goals, {}, obs_t).states
    b = rear.evaluate(prob, goals, {}, obs_t).states
    # same candidates; the KS footprint centre is 1.4227 m ahead along the heading
    assert np.allclose(b[X], a[X] + 1.4227 * a[COS]) and np.allclose(b[Y], a[Y] + 1.4227 * a[SIN])
    # the returned trajectory is the planned point's (what the executor tracks)
    tr = rear.plan(prob, "B125").trajectory
    x, y = prob.path.to_cartesian(tr["s"], tr["d"])
    assert np.allclose(tr["x"], x) and np.allclose(tr["y"], y)


def test_chosen_trajectory_is_the_feasible_argmin():
    prob = scene("straight4")
    planner = Planner()
    res = planner.plan(prob, "B125")
    ev = planner.evaluate(prob, np.array(res.goals), {}, obstacle_table(prob.obstacles.poses,
                                                                     prob.obstacles.dims))
    feasible = np.flatnonzero(ev.classes == outcomes.FEASIBLE)
    best = feasible[np.argmin(ev.cost[feasible])]
    assert np.allclose(res.stats.chosen_goal, ev.goals[best])
    assert res.stats.chosen_cost["total"] == pytest.approx(ev.cost[best])
    assert res.stats.chosen_class == "feasible" and res.stats.fcl_verified


def test_choice_does_not_depend_on_which_goal_proposed_it():
    prob = scene("straight4")
    planner = Planner()
    a = planner.plan(prob, "RL3", (2.0, 9.0, 1.5))
    # the same candidates proposed in another order (another goal first) give the same choice
    goals = np.array(a.goals)[np.random.default_rng(3).permutation(len(a.goals))]
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    ev = planner.evaluate(prob, goals, {}, obs_t)
    chosen, _, _ = planner._select(prob, ev, {}, obs_t)
    assert np.allclose(goals[chosen], a.stats.chosen_goal)
    # and the chosen goal re-planned as a single RL goal is feasible and costs the same
    c = Planner().plan(prob, "RL", a.stats.chosen_goal)
    assert c.stats.chosen_class == "feasible"
    assert c.stats.chosen_cost["total"] == pytest.approx(a.stats.chosen_cost["total"])


def test_uniform_fallback_when_proposal_is_infeasible():
    res = Planner().plan(scene("straight4"), "RL", (5.0, 15.0, 0.3))
    assert res.stats.counts["kinematic"] == 1
    assert res.stats.fallback == "uniform"
    assert res.stats.fallback_candidates == 800 and res.stats.fallback_feasible > 0
    assert res.stats.chosen_class == "feasible"


def test_brake_fallback_when_nothing_is_feasible():
    wall = [(14.0, d, 0.0) for d in (-1.0, 0.8, 2.6, 4.4)]   # road blocked 4 m ahead
    res = Planner().plan(problem(obstacles=wall), "B125")
    assert res.stats.counts["feasible"] == 0
    assert res.stats.fallback == "brake" and res.stats.fallback_feasible == 0
    assert res.trajectory["s_dot"][-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(res.trajectory["s_dot"]) <= 1e-9)


def test_empty_obstacle_list_and_zero_speed_are_defined():
    res = Planner().plan(problem(ego=FrenetState(s=10.0, s_dot=0.0)), "B125")
    assert res.stats.chosen_class == "feasible"
    assert res.stats.min_obstacle_distance is None
    assert np.all(np.isfinite(res.trajectory["x"]))
    assert res.trajectory["s_dot"][-1] > 0


@pytest.mark.parametrize("bad, match", [
    (dict(ego=FrenetState(s=np.nan, s_dot=1.0)), "ego.s"),
    (dict(ego=FrenetState(s=0.0, s_dot=-3.0)), "ego.s_dot"),
])
def test_bad_problem_is_rejected_with_the_field(bad, match):
    with pytest.raises(ProblemError, match=match):
        Planner().plan(problem(**bad), "B125")


def test_bad_obstacle_shapes_and_goal_are_rejected():
    prob = problem()
    bad = PlanningProblem(prob.path, prob.road, prob.ego,
                          Obstacles(np.zeros((1, 5, 3)), np.ones((1, 2))))
    with pytest.raises(ProblemError, match="obstacles.poses"):
        Planner().plan(bad, "B125")
    with pytest.raises(ActionError, match="goal.tau"):
        Planner().plan(prob, "RL2", (0.0, 5.0, 9.0))


@pytest.mark.parametrize("where, value, match", [
    ("poses", np.nan, "poses and dims must be finite"), ("poses", np.inf, "must be finite"),
    ("dims", np.nan, "must be finite"), ("dims", 0.0, "dims must be positive"),
    ("dims", -1.0, "dims must be positive")])
def test_bad_obstacle_values_are_rejected_and_good_ones_tabled(where, value, match):
    """The compiled check of every pose and dimension, and the table the kernels read."""
    prob = problem(obstacles=[(30.0, 0.0, 0.0), (50.0, 1.0, 2.0)])
    poses, dims = prob.obstacles.poses.copy(), prob.obstacles.dims.copy()
    tab = obstacle_table(poses, dims)
    assert np.array_equal(tab[..., :2], poses[..., :2])
    assert np.allclose(tab[..., 2], np.cos(poses[..., 2]), atol=1e-15)
    assert np.allclose(tab[..., 3], np.sin(poses[..., 2]), atol=1e-15)
    assert np.array_equal(tab[..., 4], np.broadcast_to(dims[:, :1] / 2, tab.shape[:2]))
    assert np.array_equal(tab[..., 5], np.broadcast_to(dims[:, 1:] / 2, tab.shape[:2]))
    (poses if where == "poses" else dims)[1, -1] = value
    bad = PlanningProblem(prob.path, prob.road, prob.ego, Obstacles(poses, dims))
    with pytest.raises(ProblemError, match=match):
        Planner().plan(bad, "B125")


def test_stats_record_is_complete():
    st = Planner().plan(scene("straight4"), "RL2", (2.0, 9.0, 1.5)).stats.to_dict()
    assert set(st["runtime_ms"]) >= {"generate", "check", "collide", "cost", "total"}
    assert st["min_obstacle_distance"] > 0
    assert set(st["chosen_cost"]) == {"jerk_lat", "jerk_lon", "speed", "offset", "clearance",
                                      "total"}


def test_config_is_recorded():
    d = PlannerConfig().to_dict()
    assert d["vehicle"]["length"] == pytest.approx(4.508) and d["horizon"] == 3.0


def test_the_problems_proposal_speed_bound_reaches_the_rl_candidates():
    prob = problem()
    free = Planner().plan(prob, "RL1", goal=[0.0, 14.0, 1.5])
    bounded = Planner().plan(replace(prob, max_proposal_speed=6.0), "RL1", goal=[0.0, 14.0, 1.5])
    assert free.goals[0].tolist() == [0.0, 14.0, 1.5]      # the proposal comes first
    assert bounded.goals[0].tolist() == [0.0, 6.0, 1.5]
    assert bounded.goals[:, 1].max() < free.goals[:, 1].max()
    # uniform settings ignore it
    assert np.array_equal(Planner().plan(replace(prob, max_proposal_speed=6.0), "B125").goals,
                          Planner().plan(prob, "B125").goals)
    with pytest.raises(ProblemError, match="max_proposal_speed"):
        Planner().plan(replace(prob, max_proposal_speed=float("nan")), "RL", goal=[0, 5, 1])


REACH = ProposalReach(accel=1.5, decel=2.5, lateral_min=0.1, lateral_rate=0.033)


@settings(max_examples=200, deadline=None)
@given(d=st.floats(-5, 5), v=st.floats(0, 15), tau=st.floats(0.3, 1.5),
       ego_d=st.floats(-3, 3), ego_v=st.floats(0, 30))
def test_a_proposal_within_reach_stays_in_the_domain_and_in_the_cars_reach(d, v, tau, ego_d,
                                                                           ego_v):
    g = within_reach([d, v, tau], ego_d, ego_v, REACH)
    assert np.all(g >= PAPER_DOMAIN.low) and np.all(g <= PAPER_DOMAIN.high)
    assert g[2] == tau                                   # the agent's tau is kept
    lateral = REACH.lateral_min + REACH.lateral_rate * ego_v * tau
    lo_v, hi_v = ego_v - REACH.decel * tau, ego_v + REACH.accel * tau
    # within reach where the domain allows it, the domain's nearest edge where it does not
    if PAPER_DOMAIN.low[1] <= hi_v and lo_v <= PAPER_DOMAIN.high[1]:
        assert lo_v - 1e-9 <= g[1] <= hi_v + 1e-9
    else:
        assert g[1] == (PAPER_DOMAIN.high[1] if lo_v > PAPER_DOMAIN.high[1] else 0.0)
    if abs(ego_d) <= 5:
        assert abs(g[0] - ego_d) <= lateral + 1e-9
    # a goal already within reach is not moved
    if abs(d - ego_d) <= lateral and lo_v <= v <= hi_v:
        assert np.array_equal(g, np.array([d, v, tau]))


def test_the_planner_lays_the_neighbourhood_around_the_proposal_within_reach():
    prob = problem(ego=FrenetState(s=10.0, s_dot=3.0, d=0.2))
    reach = Planner(PlannerConfig(proposal_reach=REACH))
    # a swerve of 2 m and +8 m/s in 1.5 s from 3 m/s: moved to d = 0.2 - (0.1 + 0.033 * 4.5),
    # s_dot = 3 + 2.25
    moved = reach.plan(prob, "RL2", goal=[-1.8, 11.0, 1.5])
    assert moved.goals[0] == pytest.approx([0.2 - 0.1 - 0.033 * 3.0 * 1.5, 5.25, 1.5])
    assert moved.stats.setting == "RL2" and moved.goals.shape == (125, 3)
    # without a reach (the paper's rule) the proposal is the agent's; the synthetic default
    # (STEERING_ONLY_REACH) keeps its speed and moves the offset to what the steering allows
    paper = Planner(PlannerConfig(proposal_reach=None))
    assert paper.plan(prob, "RL2", goal=[-1.8, 11.0, 1.5]).goals[0].tolist() == [
        -1.8, 11.0, 1.5]
    steering = Planner().plan(prob, "RL2", goal=[-1.8, 11.0, 1.5]).goals[0]
    assert steering[1:].tolist() == [11.0, 1.5] and -1.8 < steering[0] < 0.2
    # uniform settings ignore it
    assert np.array_equal(reach.plan(prob, "B125").goals, Planner().plan(prob, "B125").goals)


def end_jerks(d0, d_dot0, d_ddot0, d1, tau):
    """The planner's own lateral quintic's jerk at t = 0 and t = tau."""
    _, _, _, c3, c4, c5 = quintic_coefficients(d0, d_dot0, d_ddot0, d1, tau)
    return 6 * c3, 6 * c3 + 24 * c4 * tau + 60 * c5 * tau * tau


@settings(max_examples=300, deadline=None)
@given(d0=st.floats(-3, 3), d_dot0=st.floats(-2, 2), d_ddot0=st.floats(-2, 2),
       v0=st.floats(0, 30), v1=st.floats(0, 30), tau=st.floats(0.3, 5.0),
       kd=st.floats(0.05, 1.0))
def test_steerable_offsets_keep_both_end_jerks_within_the_curvature_rate(d0, d_dot0, d_ddot0,
                                                                         v0, v1, tau, kd):
    lo, hi = steerable_offsets(d0, d_dot0, d_ddot0, v0, v1, tau, kd)
    assert lo <= hi
    j0_lo, j1_lo = end_jerks(d0, d_dot0, d_ddot0, lo, tau)
    j0_hi, j1_hi = end_jerks(d0, d_dot0, d_ddot0, hi, tau)
    tol = 1e-6 * (1 + abs(d0) + abs(d_dot0) + abs(d_ddot0)) / tau ** 3
    within = all(abs(j0) <= kd * v0 ** 2 + tol and abs(j1) <= kd * v1 ** 2 + tol
                 for j0, j1 in ((j0_lo, j1_lo), (j0_hi, j1_hi)))
    if not within:     # the windows do not meet: the one offset that balances the two ends
        assert lo == hi and j0_lo == pytest.approx(-j1_lo, abs=tol)
        assert abs(j0_lo) > kd * v0 ** 2 - tol or abs(j1_lo) > kd * v1 ** 2 - tol
    # at rest laterally the window is centred on the car's own offset
    lo0, hi0 = steerable_offsets(d0, 0.0, 0.0, v0, v1, tau, kd)
    assert lo0 == pytest.approx(d0 - kd * min(v0, v1) ** 2 * tau ** 3 / 60)
    assert hi0 == pytest.approx(d0 + kd * min(v0, v1) ** 2 * tau ** 3 / 60)


def test_a_slow_cars_proposal_is_moved_within_its_steering_rate():
    """At 1.84 m/s (USA_US101-5_2) the speed-linear window let a proposal 0.19 m aside in
    1.5 s through, which breaks the curvature-rate limit (on that file's curve every
    candidate of its neighbourhood did); moved within the steering rate, the proposal itself
    is feasible, and so are more of its neighbours."""
    cfg = planning_config(PlannerConfig())
    prob = problem(ego=FrenetState(s=10.0, s_dot=1.84, d=0.65), bounds=(3.0, -3.0))
    goal = [-0.18, 10.5, 1.5]
    moved = Planner(cfg).plan(prob, "RL2", goal=goal)
    assert abs(moved.goals[0][0] - 0.65) < 0.19 - 0.1
    assert CANDIDATE_CLASSES[moved.classes[0]] == "feasible"
    assert moved.stats.fallback == "none"
    # the speed-linear window alone (a steering share no limit binds) keeps 0.19 m and fails
    loose = replace(cfg, proposal_reach=replace(cfg.proposal_reach, steer_share=1e9))
    old = Planner(loose).plan(prob, "RL2", goal=goal)
    assert old.goals[0][0] == pytest.approx(0.65 - (0.1 + 0.033 * 1.84 * 1.5))
    assert CANDIDATE_CLASSES[old.classes[0]] == "kinematic"
    assert old.stats.counts["feasible"] < moved.stats.counts["feasible"]


def test_a_commonroad_runs_neighbourhood_spreads_its_speeds_past_a_car_behind():
    """USA_US101-13_4: at 12 m/s the agent proposes braking to 3 m/s with a faster car
    behind. Moved within reach (8.25 m/s), the paper's speed offsets (+-2.25 m/s at most)
    leave every neighbour braking into the follower, so the cycle falls back to uniform
    sampling; with the offsets spread (+-4.5 m/s) the neighbourhood holds speeds that keep
    ahead of it."""
    cfg = planning_config(PlannerConfig())
    assert cfg.proposal_reach.speed_spread == 2.0
    paper = replace(cfg, proposal_reach=replace(cfg.proposal_reach, speed_spread=1.0))
    prob = problem(ego=FrenetState(s=20.0, s_dot=12.0), obstacles=[(10.0, 0.0, 14.0)])
    goal = [0.0, 3.0, 1.5]
    spread, narrow = (Planner(c).plan(prob, "RL2", goal=goal) for c in (cfg, paper))
    assert spread.goals[0] == pytest.approx([0.0, 8.25, 1.5])
    assert np.array_equal(spread.goals[0], narrow.goals[0])
    speeds = sorted(set(np.round(spread.goals[:, 1] - spread.goals[0, 1], 9)))
    assert speeds == pytest.approx([-4.5, -1.5, 0.0, 1.5, 4.5])
    assert narrow.stats.fallback == "uniform" and narrow.stats.counts["feasible"] == 0
    assert spread.stats.fallback == "none" and spread.stats.counts["feasible"] > 0
    assert spread.stats.chosen_goal[1] > 8.25 + 2.25
    # the synthetic suite (no reach) keeps the paper's offsets
    synthetic = Planner().plan(prob, "RL2", goal=goal)
    assert sorted(set(np.round(synthetic.goals[:, 1] - synthetic.goals[0, 1], 9))) == (
        pytest.approx([-2.25, -0.75, 0.0, 0.75, 2.25]))
    # so does RLA, which widens on its own, ring by ring to +-4.5 m/s (this proposal, 1.75 m/s
    # below the desired speed, starts it at RL2's rings: the next test)
    adaptive = Planner(cfg).plan(prob, "RLA", goal=goal)
    assert adaptive.stats.layer >= 2 and adaptive.stats.fallback == "none"
    assert set(np.round(adaptive.goals[:, 1] - adaptive.goals[0, 1], 9)) <= {
        0.0, 0.75, -0.75, 2.25, -2.25, 4.5, -4.5}


def test_a_reach_travels_with_the_config_and_a_bad_one_names_its_field():
    cfg = PlannerConfig(proposal_reach=REACH)
    assert PlannerConfig.from_dict(cfg.to_dict()) == cfg
    assert PlannerConfig.from_dict(PlannerConfig().to_dict()) == PlannerConfig()
    bad = cfg.to_dict()
    bad["proposal_reach"]["decel"] = -1.0
    with pytest.raises(ValueError, match="proposal_reach.decel"):
        PlannerConfig.from_dict(bad)
    with pytest.raises(ValueError, match="proposal_reach.accel"):
        Planner(PlannerConfig(proposal_reach=replace(REACH, accel=float("nan"))))
    with pytest.raises(ValueError, match="proposal_reach.speed_spread must be > 0"):
        replace(REACH, speed_spread=0.0)
    bad["proposal_reach"] = {"accel": 1.0, "sideways": 2.0}
    with pytest.raises(ValueError, match="sideways"):
        PlannerConfig.from_dict(bad)


def test_the_adaptive_setting_widens_on_while_its_choice_misses_a_closing_goal_window():
    """At 8 m/s the proposal (keep 8 m/s) is feasible but 30 m on at 2.5 s, short of a goal
    box 30.5-40 m whose window closes then (within the 3 s horizon): RLA widens until a
    plan arrives and takes it. The same box with a window that closes beyond the horizon,
    or no box at all, leaves the proposal alone (the next cycles can still get there)."""
    from l2s.planner.problem import Arrival

    prob = problem(ego=FrenetState(s=10.0, s_dot=8.0))
    planner = Planner(PlannerConfig(proposal_reach=None))
    proposal = [0.0, 8.0, 1.5]
    closing = replace(prob, arrival=Arrival(30.5, 40.0, -1.0, 1.0, 0.0, 2.5, 0.0, 30.0))
    res = planner.plan(closing, "RLA", goal=proposal)
    assert res.stats.layer >= 1 and res.stats.candidates > 1 and res.stats.fallback == "none"
    traj = res.trajectory
    assert ((traj["s"] >= 30.5) & (traj["s"] <= 40.0) & (traj["t"] <= 2.5)).any()
    later = replace(prob, arrival=Arrival(30.5, 40.0, -1.0, 1.0, 0.0, 4.0, 0.0, 30.0))
    for p in (later, prob):
        alone = planner.plan(p, "RLA", goal=proposal)
        assert alone.stats.layer == 0 and alone.stats.candidates == 1


def test_the_adaptive_setting_widens_only_while_nothing_is_feasible():
    prob = problem(ego=FrenetState(s=10.0, s_dot=8.0))
    planner = Planner(PlannerConfig(proposal_reach=None))     # the proposal as it comes
    good = planner.plan(prob, "RLA", goal=[0.0, 8.0, 1.5])
    assert good.stats.candidates == 1 and good.stats.layer == 0
    assert good.stats.chosen_class == "feasible" and good.stats.fallback == "none"
    # a proposal off the road (d = 4.9 beyond the 5.25 m edge with the car's half width):
    # widened ring by ring until a candidate is feasible, never to the uniform fallback
    bad = planner.plan(prob, "RLA", goal=[4.9, 8.0, 1.5])
    assert bad.stats.layer >= 1 and bad.stats.fallback == "none"
    k = bad.stats.layer
    assert bad.stats.candidates == (2 * k + 1) ** 3 == sum(bad.stats.counts.values())
    assert bad.classes[:1].tolist() != [outcomes.FEASIBLE]
    # the rings evaluated up to layer k are RL<k>'s candidate set: the same choice
    fixed = planner.plan(prob, f"RL{k}", goal=[4.9, 8.0, 1.5])
    assert sorted(map(tuple, bad.goals)) == sorted(map(tuple, fixed.goals))
    assert bad.stats.chosen_goal == fixed.stats.chosen_goal
    # one layer fewer had nothing feasible
    if k >= 1:
        assert Planner(replace(planner.config, fallback_setting="")).plan(
            prob, f"RL{k - 1}", goal=[4.9, 8.0, 1.5]).stats.fallback == "brake"


def test_a_commonroad_rla_starts_at_rl2s_rings_for_a_proposal_slower_than_it_could_be():
    """USA_US101-27_1: the agent for real traffic proposes 1-2 m/s below the desired speed,
    feasible, so RLA drove it alone and ran out of time. On a CommonRoad run such a
    proposal starts at RL2's rings and the cost picks a faster goal among them; one at the
    speed within reach still drives alone, and the synthetic suite (no reach) keeps the
    paper's start."""
    cfg = planning_config(PlannerConfig())
    reach = cfg.proposal_reach
    assert (reach.adaptive_slow_margin, reach.adaptive_slow_layer) == (0.75, 2)
    prob = problem(ego=FrenetState(s=10.0, s_dot=9.0))     # desired speed 10 m/s
    slow = [0.0, 8.0, 1.5]             # within reach: 9 - 2.5 tau .. 9 + 1.5 tau
    wide = Planner(cfg).plan(prob, "RLA", goal=slow)
    assert wide.stats.layer == 2 and wide.stats.candidates == 125
    assert wide.goals[0] == pytest.approx(slow) and wide.stats.fallback == "none"
    assert wide.stats.chosen_goal[1] > slow[1] + 0.5
    # the same set as RL2 in the paper's offsets, so the same choice
    paper = replace(cfg, proposal_reach=replace(reach, speed_spread=1.0))
    fixed = Planner(paper).plan(prob, "RL2", goal=slow)
    assert sorted(map(tuple, wide.goals)) == sorted(map(tuple, fixed.goals))
    assert wide.stats.chosen_goal == fixed.stats.chosen_goal
    for setting, layer, n in (("RLA1", 1, 27), ("RLA", 2, 125)):   # capped at the last layer
        stats = Planner(cfg).plan(prob, setting, goal=slow).stats
        assert (stats.layer, stats.candidates) == (layer, n)
    # a proposal as fast as it could ask (the desired speed) and one just within the margin
    for speed in (10.0, 9.3):
        alone = Planner(cfg).plan(prob, "RLA", goal=[0.0, speed, 1.5])
        assert alone.stats.layer == 0 and alone.stats.candidates == 1
    # a proposal held under a corner's bound (8 m/s here) asks for all it may
    cornering = replace(prob, max_proposal_speed=8.0)
    assert Planner(cfg).plan(cornering, "RLA", goal=slow).stats.candidates == 1
    # the start is the paper's where the reach says 0 layers, and on the synthetic suite
    off = replace(cfg, proposal_reach=replace(reach, adaptive_slow_layer=0))
    for planner in (Planner(off), Planner()):
        assert planner.plan(prob, "RLA", goal=slow).stats.candidates == 1
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="proposal_reach.adaptive_slow_layer"):
            replace(reach, adaptive_slow_layer=bad)
    with pytest.raises(ValueError, match="proposal_reach.adaptive_slow_margin"):
        replace(reach, adaptive_slow_margin=float("nan"))


def test_an_adaptive_run_that_finds_nothing_falls_back_to_uniform():
    # a wall of obstacles across the road right ahead: no neighbour of the proposal survives
    prob = problem(ego=FrenetState(s=10.0, s_dot=10.0),
                   obstacles=[(22.0, d, 0.0) for d in (-1.0, 1.0, 3.0, 5.0)])
    res = Planner().plan(prob, "RLA", goal=[0.0, 14.0, 1.5])
    assert res.stats.layer == 3 and res.stats.candidates == 343
    assert res.stats.fallback in ("uniform", "brake")


@pytest.mark.parametrize("setting, marked", [("B125", False), ("RL2", True), ("RLA", True)])
def test_the_viewers_candidate_message_marks_the_proposal_in_both_rl_kinds(setting, marked):
    from l2s.net import messages, wire
    from services.planner.service import candidate_message

    goal = np.array([0.0, 10.0, 1.5]) if marked else None
    result = Planner().plan(problem(), setting, goal=goal, keep_candidates=True)
    msg = messages.read_candidates(wire.decode(candidate_message("0" * 32, 0, "plan0", setting, result)))
    assert ("proposal" in msg) == marked
    if marked:                   # the marked row is the agent's proposal itself
        assert np.allclose(result.goals[msg["proposal"]], goal)
        assert len(msg["xy"]) == len(result.goals)
    chosen = messages.candidate_metres(msg, "chosen")   # 7 poses: every 5th and the last
    assert chosen.shape == (7, 2)
    assert np.allclose(chosen[-1], (result.trajectory["x"][-1], result.trajectory["y"][-1]),
                       atol=0.1)


def test_trajectory_clearance_is_the_exact_minimum_over_every_pair():
    """The compiled minimum (with its circle lower bound) equals the box-distance ufunc's
    minimum over all (step, obstacle) pairs, overlaps (0) included."""
    from l2s.core.boxes import box_distance
    from l2s.core.vehicle import Vehicle
    from l2s.planner.collision import trajectory_obstacle_distance

    rng, veh = np.random.default_rng(1), Vehicle()
    zeros = 0
    for _ in range(300):
        k, t = int(rng.integers(1, 8)), 31
        poses = np.concatenate([rng.uniform(-30, 30, (k, t, 2)), rng.uniform(-3, 3, (k, t, 1))],
                               axis=-1)
        tab = obstacle_table(poses, rng.uniform(1.0, 6.0, (k, 2)))
        tr = {"x": rng.uniform(-20, 20, t), "y": rng.uniform(-20, 20, t),
              "psi": rng.uniform(-3, 3, t)}
        ref = box_distance(tr["x"][None], tr["y"][None], np.cos(tr["psi"])[None],
                           np.sin(tr["psi"])[None], veh.half_length, veh.half_width,
                           *(tab[..., m] for m in range(6))).min()
        assert trajectory_obstacle_distance(tr, tab, veh) == pytest.approx(ref, abs=1e-12)
        zeros += ref == 0.0
    assert 0 < zeros < 300


def test_one_planner_reuses_its_buffers_and_plans_as_a_fresh_one():
    # the candidates of one cycle are written over the last one's: what a cycle decides,
    # and the candidates it kept, never depend on the cycles planned before it
    scenes = [scene(name) for name in ("straight4", "straight4")]
    reused = Planner()
    fallback = reused.plan(scene("straight4"), "RL", (5.0, 15.0, 0.3))   # two goal sets
    assert fallback.stats.fallback == "uniform"
    kept = reused.plan(scenes[0], "B125", keep_candidates=True)
    xy = [a.copy() for a in kept.candidate_xy]
    for prob, setting in ((scenes[1], "B125"), (scenes[1], "B800"), (scenes[0], "RL2")):
        goal = (0.0, 8.0, 1.0) if setting == "RL2" else None
        a, b = reused.plan(prob, setting, goal), Planner().plan(prob, setting, goal)
        assert a.stats.to_dict()["chosen_goal"] == b.stats.to_dict()["chosen_goal"]
        assert np.array_equal(a.classes, b.classes)
        assert a.stats.chosen_cost == b.stats.chosen_cost
        assert all(np.array_equal(a.trajectory[k], b.trajectory[k]) for k in a.trajectory)
    # the kept candidates are the result's own, not views of a buffer planned over since
    assert all(np.array_equal(a, b) for a, b in zip(kept.candidate_xy, xy))


def test_scratch_gives_each_take_of_a_cycle_its_own_buffer():
    scratch = Scratch()
    outside = scratch.take(4, 31)
    assert outside.shape == (len(FIELDS), 4, 31) and outside is not scratch.take(4, 31)
    scratch.start()
    a, b, c = scratch.take(4, 31), scratch.take(4, 31), scratch.take(2, 31)
    assert len({id(a), id(b), id(c)}) == 3 and c.shape == (len(FIELDS), 2, 31)
    scratch.finish()
    scratch.start()
    assert scratch.take(4, 31) is a and scratch.take(4, 31) is b and scratch.take(4, 31) is not a
    scratch.start()                     # a cycle inside it never gets a buffer it holds
    inner = scratch.take(4, 31)
    assert all(inner is not x for x in (a, b))
    scratch.finish()
    assert scratch.take(4, 31) is not inner     # the outer cycle goes on counting
    scratch.finish()
    assert scratch.take(4, 31) is not a         # outside a cycle: fresh
    planner = copy.deepcopy(Planner())          # a planner copies (without its buffers)
    assert planner.plan(scene("straight4"), "B125").stats.chosen_class == "feasible"


@settings(max_examples=40, deadline=None)
@given(v=st.floats(0.0, 45.0), a0=st.floats(-6.0, 3.0), ks=st.booleans(),
       d0=st.floats(-1.0, 3.0), dd0=st.floats(-2.0, 2.0),
       radius=st.sampled_from([None, 120.0, -200.0, 400.0]))
def test_speeds_beyond_the_reachable_window_are_all_beyond_the_cars_limits(v, a0, ks, d0, dd0,
                                                                           radius):
    # a uniform grid in a scene's domain samples only the speeds the car can reach: every
    # goal it leaves out breaks the car's limits (or leaves Gamma), so no feasible one is lost
    config = PlannerConfig(vehicle=planning_vehicle()) if ks else PlannerConfig()
    veh = config.vehicle
    domain = ActionDomain([-1.5, 0.0, 0.3], [3.5, 56.0, 1.5])
    window = reachable_speeds(domain, v, veh.a_max, veh.v_switch)
    assert window.low[1] >= domain.low[1] and window.high[1] <= domain.high[1]
    assert window.low[1] <= v <= window.high[1] or v > domain.high[1]
    speeds = np.linspace(0.0, 56.0, 113)
    outside = speeds[(speeds < window.low[1]) | (speeds > window.high[1])]
    if not outside.size:
        return
    goals = np.array([(d, s, tau) for d in (0.0, 1.0) for s in outside
                      for tau in (0.3, 0.9, 1.5)])
    path = None if radius is None else reference_path(
        arc_polyline(abs(radius), 500.0, left=radius > 0))
    prob = problem(length=500.0, ego=FrenetState(s=10.0, s_dot=v, s_ddot=a0, d=d0, d_dot=dd0),
                   path=path)
    planner = Planner(config)
    ev = planner.evaluate(prob, goals, {}, obstacle_table(prob.obstacles.poses,
                                                          prob.obstacles.dims))
    assert not np.any(ev.classes == outcomes.FEASIBLE)


def test_a_scene_grid_at_highway_speed_samples_reachable_speeds_the_papers_grid_is_kept():
    veh = Vehicle()
    assert reachable_speeds(PAPER_DOMAIN, 33.0, veh.a_max, veh.v_switch) is PAPER_DOMAIN
    slow = ActionDomain([-1.5, 0.0, 0.3], [3.5, 15.0, 1.5])
    assert reachable_speeds(slow, 5.0, veh.a_max, veh.v_switch) is slow
    domain = ActionDomain([-1.5, 0.0, 0.3], [3.5, 41.25, 1.5])
    prob = replace(problem(length=500.0, ego=FrenetState(s=10.0, s_dot=33.0)), domain=domain,
                   desired_speed=33.0)
    res = Planner().plan(prob, "B800")
    window = reachable_speeds(domain, 33.0, veh.a_max, veh.v_switch)
    assert 10.0 < window.low[1] < 33.0 < window.high[1] < 41.25
    assert res.goals[:, 1].min() >= window.low[1] - 1e-9
    assert res.goals[:, 1].max() <= window.high[1] + 1e-9
    assert 33.0 in res.goals[:, 1]                 # the desired speed stays on the grid
    # the same grid over all of [0, 41.25] m/s: fewer candidates the car can drive
    full = Planner().evaluate(prob, np.asarray(uniform_goals(800, domain, 33.0)), {},
                              obstacle_table(prob.obstacles.poses, prob.obstacles.dims))
    assert res.stats.counts["feasible"] > 1.4 * int(np.sum(full.classes == outcomes.FEASIBLE))


@pytest.mark.parametrize("setting", ["RL2", "RLA"])
def test_repeated_goals_get_the_results_of_their_own_evaluation(setting):
    """A neighbourhood clipped at the domain's edge repeats goals; the planner works each
    distinct goal out once. Every candidate's class, terms, cost and states are the ones it
    gets evaluated alone, and plan() chooses what it chose before."""
    prob = problem(obstacles=[(30.0, 0.0, 6.0)], ego=FrenetState(s=10.0, s_dot=1.0))
    planner = Planner(PlannerConfig(proposal_reach=None))     # the neighbourhood as sampled
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    goals = np.asarray(sample_goals(setting, (0.3, 0.5, 1.45)), float)
    assert distinct_goals(goals) is not None                 # repeats to work out once
    ev = planner.evaluate(prob, goals, {}, obs_t)
    for i in range(goals.shape[0]):
        one = planner.evaluate(prob, goals[i:i + 1], {}, obs_t)
        assert ev.classes[i] == one.classes[0] and ev.cost[i] == one.cost[0]
        assert all(ev.terms[k][i] == one.terms[k][0] for k in one.terms)
        assert np.array_equal(ev.candidate_states(X)[i], one.states[X][0])
    assert len(set(CANDIDATE_CLASSES[c] for c in ev.classes)) > 1
    res = planner.plan(prob, setting, goal=np.array((0.3, 0.5, 1.45)), keep_candidates=True)
    assert res.candidate_xy[0].shape[0] == res.goals.shape[0]
    best = np.flatnonzero(ev.classes == outcomes.FEASIBLE)
    if setting == "RL2":
        assert res.stats.chosen_goal == goals[best[np.argmin(ev.cost[best])]].tolist()


def test_the_adaptive_rings_keep_each_candidates_own_results_across_repeats():
    """RLA's rings, clipped at the domain's edge (a standing goal of 0.3 s), repeat goals
    within and across rings; the rings are joined with their rows (`Evaluation.concat`).
    At 10 m/s before a wall of standing cars it widens to layer 3, and every candidate's
    class, cost and states are the ones it gets evaluated alone."""
    prob = problem(ego=FrenetState(s=10.0, s_dot=10.0),
                   obstacles=[(35.0, d, 0.0) for d in (-1.0, 1.0, 3.0, 5.0)])
    planner = Planner(PlannerConfig(proposal_reach=None))
    obs_t = obstacle_table(prob.obstacles.poses, prob.obstacles.dims)
    ev, chosen, _, _, layer = planner._widen(prob, "RLA", np.array([0.0, 0.0, 0.3]), {}, obs_t)
    assert layer == 3 and chosen is not None and ev.goals.shape == (343, 3)
    # repeats within a ring are worked out once, a goal an earlier ring had is again
    assert ev.rows is not None and len(distinct_goals(ev.goals)[0]) < ev.states.shape[1] < 343
    xs = ev.candidate_states(X)
    for i in range(ev.goals.shape[0]):
        one = planner.evaluate(prob, ev.goals[i:i + 1], {}, obs_t)
        # (the exact check of a chosen candidate may have turned it into an obstacle case)
        assert ev.classes[i] in (one.classes[0], outcomes.OBSTACLE)
        assert ev.cost[i] == one.cost[0] and np.array_equal(xs[i], one.states[X][0])
    assert ev.classes[chosen] == outcomes.FEASIBLE
