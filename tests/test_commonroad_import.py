"""CommonRoad import, judged by CommonRoad's own code.

Files are built with commonroad-io from an exported generated scenario (test suite, seed 0,
index 4: a straight two-lane road along +x, lanes at y = 0 and y = 3.5 cut into 19.09 m
lanelets 1001..1011 / 2001..2011, the ego at (5, 0) heading +x at 7.0 m/s). A run's success
is CommonRoad's `GoalRegion.is_reached` on the episode's executed states (the episode's own
goal test is made to never fire, so the run goes on and CommonRoad decides), collisions are
the drivability checker's.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from l2s.planner.planner import Planner
from l2s.sim.commonroad_io import export_commonroad, load_commonroad
from l2s.sim.episode import EpisodeConfig
from l2s.sim.evaluate import run_episode
from l2s.sim.generator import generate_scenario
from l2s.sim.scenario import Goal, ScenarioError

BASE = ("test", 0, 4)


# ------------------------------------------------------------------ building files
def base_file(tmp_path, keep_obstacles: bool = False):
    """(commonroad Scenario, PlanningProblemSet) of the base road, obstacles removed."""
    from commonroad.common.file_reader import CommonRoadFileReader

    path = tmp_path / "base.xml"
    export_commonroad(generate_scenario(*BASE), str(path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cr, pps = CommonRoadFileReader(str(path)).open()
    if not keep_obstacles:
        for o in list(cr.obstacles):
            cr.remove_obstacle(o)
    return cr, pps


def write(tmp_path, cr, pps, name: str = "case.xml") -> str:
    import contextlib
    import io

    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile

    path = str(tmp_path / name)
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        CommonRoadFileWriter(cr, pps, author="t", affiliation="t", source="t",
                             tags=set()).write_to_file(path, OverwriteExistingFile.ALWAYS)
    return path


def rect(x0, x1, y0, y1):
    from commonroad.geometry.shape import Rectangle

    return Rectangle(x1 - x0, y1 - y0, np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)]), 0.0)


def goal_state(t0, t1, position=None, velocity=None, orientation=None):
    from commonroad.common.util import AngleInterval, Interval
    from commonroad.scenario.state import CustomState

    kw = {"time_step": Interval(t0, t1)}
    if position is not None:
        kw["position"] = position
    if velocity is not None:
        kw["velocity"] = Interval(*velocity)
    if orientation is not None:
        kw["orientation"] = AngleInterval(*orientation)
    return CustomState(**kw)


def set_goal(pps, states, lanelets=None, problem_id=None):
    from commonroad.planning.goal import GoalRegion

    pid = problem_id if problem_id is not None else sorted(pps.planning_problem_dict)[0]
    pps.planning_problem_dict[pid].goal = GoalRegion(states, lanelets)


def initial_state(x, y, v, t=0):
    from commonroad.scenario.state import InitialState

    return InitialState(time_step=t, position=np.array([x, y]), orientation=0.0, velocity=v,
                        acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)


def moving_obstacle(oid, x0, y, v, t_first, t_last, shape):
    """A car driving along +x at v from time step t_first to t_last."""
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    def pos(t):
        return np.array([x0 + v * 0.1 * (t - t_first), y])

    init = InitialState(time_step=t_first, position=pos(t_first), orientation=0.0, velocity=v,
                        acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    states = [CustomState(time_step=t, position=pos(t), orientation=0.0, velocity=v)
              for t in range(t_first + 1, t_last + 1)]
    return DynamicObstacle(oid, ObstacleType.CAR, shape, init,
                           TrajectoryPrediction(Trajectory(t_first + 1, states), shape))


def s_of(sc, xs, y: float = 0.0) -> np.ndarray:
    """Gamma's arc length at points (x, y) of the base road."""
    xs = np.asarray(xs, float)
    return sc.path.to_curvilinear(xs, np.full_like(xs, y))[0]


# ------------------------------------------------------------------ judging runs
@pytest.fixture
def cr_decides(monkeypatch):
    """The episode's own goal box never ends a run: CommonRoad's goal test decides."""
    monkeypatch.setattr(Goal, "reached", lambda self, s, d, t: False)


def drive(sc, setting="B125"):
    return run_episode(sc, EpisodeConfig(setting), Planner())


def ks_states(sc, ep):
    from commonroad.scenario.state import KSState

    t0 = sc.commonroad.initial_time_step
    return [KSState(time_step=t0 + k, position=np.array([r["x"], r["y"]]), velocity=r["v"],
                    orientation=float(r["psi"]), steering_angle=0.0)
            for k, r in enumerate(ep.ego_log)]


def reached_steps(goal, states) -> list[int]:
    """Time steps at which commonroad-io's GoalRegion.is_reached says yes."""
    return [st.time_step for st in states if goal.is_reached(st)]


def target_is_in_commonroad_goal(sc, n: int = 25) -> bool:
    """Every point of l2s's target stretch on Gamma (d = 0), at a time step inside the
    target's window, is one commonroad-io's GoalRegion.is_reached accepts."""
    from commonroad.scenario.state import KSState

    g = sc.goal
    s = np.linspace(g.s_lo + 1e-3, g.s_hi - 1e-3, n)
    x, y = sc.path.to_cartesian(s, np.zeros_like(s))
    psi = sc.path.heading_at(s)
    t = sc.commonroad.initial_time_step + int(round(0.5 * (g.t_lo + g.t_hi) / sc.dt))
    goal = sc.commonroad.problem.goal
    return all(goal.is_reached(KSState(time_step=t, position=np.array([x[i], y[i]]),
                                       velocity=0.0, orientation=float(psi[i]),
                                       steering_angle=0.0))
               for i in range(n) if not goal.state_list[sc.meta["goal_state"]].has_value(
                   "velocity"))


def collides(sc, ep) -> bool:
    """The drivability checker's verdict on the executed footprints."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import (
        create_collision_checker, create_collision_object)

    states = ks_states(sc, ep)
    v = ep.vehicle
    ego = create_collision_object(TrajectoryPrediction(
        Trajectory(states[0].time_step, states), Rectangle(v.length, v.width)))
    return bool(create_collision_checker(sc.commonroad.scenario).collide(ego))


# ------------------------------------------------------------------ goals
def test_shape_group_goal_targets_its_first_shape_and_commonroad_says_reached(
        tmp_path, cr_decides):
    """Two rectangles 60 m apart: the target is the first (not a lanelet under it), and
    CommonRoad accepts every point of the target and says the run reached the goal."""
    from commonroad.geometry.shape import ShapeGroup

    cr, pps = base_file(tmp_path)
    first, second = rect(52, 58, -1.5, 1.5), rect(112, 118, -1.5, 1.5)
    set_goal(pps, [goal_state(0, 250, ShapeGroup([first, second]))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert sc.meta["goal_kind"] == "ShapeGroup"
    s_first = s_of(sc, [52.0, 58.0])          # the first rectangle's ends on Gamma
    assert s_first[0] - 0.5 <= sc.goal.s_lo < sc.goal.s_hi <= s_first[1] + 0.5
    assert target_is_in_commonroad_goal(sc)
    ep = drive(sc)
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))


def test_goal_velocity_interval_is_met_at_the_goal_without_crawling_there(tmp_path,
                                                                          cr_decides):
    """A goal of [0, 1] m/s 120 m ahead: the ego cruises first (it does not crawl from
    the start), brakes into the goal, and CommonRoad says reached."""
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 300, rect(120, 140, -1.5, 1.5), velocity=(0.0, 1.0))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    ep = drive(sc)
    v = np.array([r["v"] for r in ep.ego_log])
    assert v[:50].mean() > 8.0 and v[50] > 10.0         # started at 7.0 m/s and sped up
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))


def test_goal_orientation_interval_is_met(tmp_path, cr_decides):
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 200, rect(90, 110, -1.5, 1.5), orientation=(-0.1, 0.1))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert target_is_in_commonroad_goal(sc)
    ep = drive(sc)
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))


def test_goal_orientation_opposing_the_lanes_is_refused_with_the_reason(tmp_path):
    """A goal that asks the car to face against the only lane through it (DEU_Muc-1_1 of
    the pool: east on a lane running west) cannot be reached driving forward: refused; one
    60 degrees off is still a target (a lane change turns the car that far)."""
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 200, rect(90, 110, -1.5, 1.5), orientation=(3.0, 3.3))])
    with pytest.raises(ScenarioError, match=r"goal state 0 .* asks for an orientation in "
                                            r"\[3\.000, 3\.300\] rad, more than 90 degrees"):
        load_commonroad(write(tmp_path, cr, pps))
    set_goal(pps, [goal_state(0, 200, rect(90, 110, -1.5, 1.5), orientation=(1.0, 1.2))])
    assert load_commonroad(write(tmp_path, cr, pps)).goal is not None


def test_time_only_goal_drives_the_survival_route_safely_until_the_window(tmp_path,
                                                                          cr_decides):
    """No position: the route is commonroad-route-planner's survival route, the target the
    route's end, the time limit the window's end; CommonRoad: reached, no collision."""
    from commonroad_route_planner.route_planner import RoutePlanner

    cr, pps = base_file(tmp_path)
    from commonroad.geometry.shape import Rectangle
    cr.add_objects(moving_obstacle(900, 40.0, 0.0, 3.0, 0, 200, Rectangle(4.5, 1.8)))
    set_goal(pps, [goal_state(60, 60)])
    path = write(tmp_path, cr, pps)
    sc = load_commonroad(path)
    assert sc.meta["goal_kind"] == "time" and sc.time_limit == pytest.approx(6.0)
    pp = sc.commonroad.problem
    survival = RoutePlanner(sc.commonroad.scenario.lanelet_network, pp).plan_routes()
    assert sc.meta["route"] == list(survival[0].lanelet_ids)
    end = np.asarray(sc.commonroad.scenario.lanelet_network.find_lanelet_by_id(
        sc.meta["route"][-1]).center_vertices[-1])
    s_end = float(sc.path.to_curvilinear(end[:1], end[1:])[0][0])
    assert sc.goal.s_hi == pytest.approx(s_end, abs=1.0)
    ep = drive(sc)
    assert reached_steps(pp.goal, ks_states(sc, ep)) == [60]
    assert not collides(sc, ep)


def test_two_goal_states_the_reachable_one_is_targeted_and_reached(tmp_path, cr_decides):
    """Goal state 0 lies behind the ego, goal state 1 ahead: the file imports with goal
    state 1 as the target; with goal state 0 alone it is refused (below)."""
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 200, rect(0.5, 3.5, -1.5, 1.5)),
                   goal_state(0, 200, rect(80, 95, -1.5, 1.5))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert sc.meta["goal_state"] == 1
    ep = drive(sc)
    from commonroad.planning.goal import GoalRegion

    states = ks_states(sc, ep)
    assert reached_steps(sc.commonroad.problem.goal, states)
    assert reached_steps(GoalRegion([sc.commonroad.problem.goal.state_list[1]]), states)


def test_goal_behind_the_start_is_refused_with_the_reason(tmp_path):
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 200, rect(0.5, 3.5, -1.5, 1.5))])
    with pytest.raises(ScenarioError, match="goal state 0 .* lies behind the initial state"):
        load_commonroad(write(tmp_path, cr, pps))


def test_goal_reached_only_through_a_lane_change(tmp_path, cr_decides):
    """The goal lies in the left lane only: the route changes lanes (a same-direction
    neighbour), Gamma ends in the goal lane and CommonRoad says reached."""
    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 250, rect(100, 125, 2.3, 4.7))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert sc.meta["lane_changes"] == 1
    assert sc.meta["route"][0] == 1001 and 2000 < sc.meta["route"][-1] < 3000
    x, y = sc.path.to_cartesian(np.array([sc.goal.s_lo, sc.goal.s_hi]), np.zeros(2))
    assert np.allclose(y, 3.5, atol=0.3)
    assert target_is_in_commonroad_goal(sc)
    ep = drive(sc)
    assert reached_steps(sc.commonroad.problem.goal, ks_states(sc, ep))


def test_lanelet_goal_named_by_the_file(tmp_path):
    from commonroad.geometry.shape import ShapeGroup

    cr, pps = base_file(tmp_path)
    net = cr.lanelet_network
    ll = net.find_lanelet_by_id(1006)
    set_goal(pps, [goal_state(0, 200, ShapeGroup([ll.polygon]))], {0: [1006]})
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert sc.meta["goal_kind"] == "lanelets" and sc.meta["route"][-1] == 1006
    s0, s1 = s_of(sc, [ll.center_vertices[0, 0], ll.center_vertices[-1, 0]])
    assert sc.goal.s_lo == pytest.approx(s0, abs=0.5)
    assert sc.goal.s_hi == pytest.approx(s1, abs=0.5)
    assert target_is_in_commonroad_goal(sc)


# ------------------------------------------------------------------ planning problems, time
def test_every_planning_problem_can_be_chosen(tmp_path, cr_decides):
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem

    cr, pps = base_file(tmp_path)
    set_goal(pps, [goal_state(0, 200, rect(90, 110, -1.5, 1.5))])
    pps.add_planning_problem(PlanningProblem(
        7, initial_state(20.0, 3.5, 5.0),
        GoalRegion([goal_state(0, 150, rect(60, 80, 2.0, 5.0))])))
    path = write(tmp_path, cr, pps)
    first = load_commonroad(path)
    assert first.meta["planning_problem_id"] == 1 and first.commonroad.problem_id == 1
    second = load_commonroad(path, planning_problem=7)
    assert second.meta["planning_problem_id"] == 7 and second.commonroad.problem_id == 7
    assert (second.ego.x, second.ego.y, second.ego.v) == pytest.approx((20.0, 3.5, 5.0))
    assert second.meta["planning_problems"] == [1, 7]
    with pytest.raises(ScenarioError, match=r"no planning problem 3; the file has .*\[1, 7\]"):
        load_commonroad(path, planning_problem=3)
    ep = drive(second)
    states = ks_states(second, ep)
    assert reached_steps(second.commonroad.problem.goal, states)
    assert not reached_steps(first.commonroad.problem.goal, states)


def test_initial_time_step_puts_obstacles_in_phase(tmp_path):
    """t0 = 25: episode step k is CommonRoad step 25 + k for every obstacle (one that left
    before t0 is gone, one that enters later appears then); the goal window and the time
    limit count from t0."""
    from commonroad.geometry.shape import Rectangle

    cr, pps = base_file(tmp_path)
    car = Rectangle(4.5, 1.8)
    cr.add_objects([moving_obstacle(901, 30.0, 3.5, 4.0, 0, 300, car),
                    moving_obstacle(902, 60.0, 3.5, 2.0, 0, 20, car),       # gone at t0
                    moving_obstacle(903, 90.0, 3.5, 1.0, 60, 200, car)])    # enters at 60
    pid = sorted(pps.planning_problem_dict)[0]
    pps.planning_problem_dict[pid].initial_state = initial_state(5.0, 0.0, 7.0, t=25)
    set_goal(pps, [goal_state(100, 225, rect(90, 110, -1.5, 1.5))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    assert sc.commonroad.initial_time_step == 25 and sc.meta["initial_time_step"] == 25
    assert sc.time_limit == pytest.approx(20.0)
    assert (sc.goal.t_lo, sc.goal.t_hi) == pytest.approx((7.5, 20.0))
    ids = [o.id for o in sc.obstacles]
    assert 902 not in ids
    for k in range(0, sc.steps + 1):
        poses, _, present = sc.obstacle_state(k)
        for i, oid in enumerate(ids):
            st = sc.commonroad.scenario.obstacle_by_id(oid).state_at_time(25 + k)
            assert present[i] == (st is not None)
            if st is not None:
                assert poses[i, :2] == pytest.approx(st.position, abs=1e-9)
                assert poses[i, 2] == pytest.approx(st.orientation, abs=1e-9)


# ------------------------------------------------------------------ obstacle shapes
def _box(x, y, psi, length, width):
    from shapely.geometry import Polygon

    c, s = np.cos(psi), np.sin(psi)
    u = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]) * [length, width]
    return Polygon(np.column_stack([x + c * u[:, 0] - s * u[:, 1],
                                    y + s * u[:, 0] + c * u[:, 1]]))


def test_obstacle_shapes_keep_their_offset_and_orientation(tmp_path):
    """A polygon with an offset centre, a rectangle with centre offset and orientation, a
    circle and a shape group on a turning obstacle: each step's l2s box holds commonroad-io's
    occupancy at that step (the rectangle exactly) and is not much larger."""
    from commonroad.geometry.shape import Circle, Polygon, Rectangle, ShapeGroup
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    cr, pps = base_file(tmp_path)
    shapes = {
        801: Polygon(np.array([[0.5, -0.6], [3.2, -0.4], [3.6, 0.9], [1.4, 1.5], [0.2, 0.8]])),
        802: Rectangle(4.0, 1.8, np.array([0.9, -0.4]), 0.35),
        803: Circle(1.1, np.array([0.6, 0.3])),
        804: ShapeGroup([Rectangle(2.0, 1.6, np.array([1.0, 0.0])),
                         Circle(0.7, np.array([-0.8, 0.2]))]),
    }
    for oid, shape in shapes.items():
        poses = [(30.0 + 3.0 * k, 1.0 + 0.05 * k * k, 0.04 * k) for k in range(41)]
        init = InitialState(time_step=0, position=np.array(poses[0][:2]), orientation=poses[0][2],
                            velocity=3.0, acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
        states = [CustomState(time_step=k, position=np.array(p[:2]), orientation=p[2],
                              velocity=3.0) for k, p in enumerate(poses) if k]
        cr.add_objects(DynamicObstacle(oid, ObstacleType.CAR, shape, init,
                                       TrajectoryPrediction(Trajectory(1, states), shape)))
    set_goal(pps, [goal_state(0, 200, rect(90, 110, -1.5, 1.5))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    back = {o.id: i for i, o in enumerate(sc.obstacles)}
    for oid in shapes:
        i = back[oid]
        length, width = sc.obstacle_dims[i]
        obstacle = sc.commonroad.scenario.obstacle_by_id(oid)
        for k in range(0, 41, 4):
            poses, _, present = sc.obstacle_state(k)
            assert present[i]
            box = _box(*poses[i], length, width)
            occ = obstacle.occupancy_at_time(k).shape
            parts = occ.shapes if hasattr(occ, "shapes") else [occ]
            from shapely.ops import unary_union

            from shapely.geometry import Point

            # (a Circle's shapely_object has half its radius in commonroad-io 2024.3)
            exact = unary_union([Point(*p.center).buffer(p.radius, 64)
                                 if isinstance(p, Circle) else p.shapely_object
                                 for p in parts])
            assert box.buffer(1e-6).covers(exact)
            if oid == 802:
                assert box.symmetric_difference(exact).area < 1e-6
            else:
                assert box.area < 1.8 * exact.area


def test_static_obstacle_stands_throughout(tmp_path):
    cr, pps = base_file(tmp_path, keep_obstacles=True)
    static = [o for o in cr.static_obstacles]
    assert static
    set_goal(pps, [goal_state(0, 200, rect(150, 170, -1.5, 1.5))])
    sc = load_commonroad(write(tmp_path, cr, pps))
    i = [o.id for o in sc.obstacles].index(static[0].obstacle_id)
    for k in (0, 100, sc.steps):
        poses, _, present = sc.obstacle_state(k)
        assert present[i]
        assert poses[i, :2] == pytest.approx(static[0].occupancy_at_time(k).shape.center)


# ------------------------------------------------------------------ real files
POOL = ["DEU_Gar-1_2_T-1.xml", "USA_US101-27_1_T-1.xml"]


def test_pool_files_time_only_and_lane_change(shared_dir, cr_decides):
    """DEU_Gar-1_2: a time-only goal (exact step 20): driven safely, CommonRoad says reached.
    USA_US101-27_1: a rectangle goal reached through a lane change, as the route planner
    routes it ([16, 19])."""
    pool = shared_dir / "scenarios" / "commonroad-pool"
    gar = load_commonroad(str(pool / POOL[0]))
    assert gar.meta["goal_kind"] == "time" and gar.time_limit == pytest.approx(2.0)
    ep = drive(gar)
    assert reached_steps(gar.commonroad.problem.goal, ks_states(gar, ep)) == [20]
    assert not collides(gar, ep)
    us101 = load_commonroad(str(pool / POOL[1]))
    assert us101.meta["route"] == [16, 19] and us101.meta["lane_changes"] == 1
    assert us101.meta["goal_kind"] == "Rectangle"


def test_static_obstacles_are_kept_once_and_drive_as_a_per_step_table_would():
    """A static obstacle is one pose (4,000 of them are no 4,000 x steps tables), and the
    episode sees it exactly as it saw the table of identical rows it replaces."""
    import dataclasses

    from l2s.sim.commonroad_io import load_commonroad_bytes
    from l2s.sim.episode import Episode, EpisodeConfig
    from l2s.tools.bench_upload import documents

    plain, crowded = documents(4000)
    big = load_commonroad_bytes(crowded.encode(), "crowded.xml")
    assert sum(o.static for o in big.obstacles) == 4001
    assert all(o.poses.shape == (1, 3) for o in big.obstacles if o.static)
    assert big._dyn_poses.shape[0] == len(big.obstacles) - 4001
    assert big._static_poses.shape == (4001, 3)

    sc = load_commonroad_bytes(plain.encode(), "plain.xml")
    n = sc._n
    tabled = [dataclasses.replace(o, static=False, poses=np.tile(o.poses[0], (n, 1)),
                                  speed=np.zeros(n)) if o.static else o for o in sc.obstacles]
    ref = load_commonroad_bytes(plain.encode(), "plain.xml")
    ref.obstacles = tabled
    ref._n = 0
    ref.prepare()
    assert any(o.static for o in sc.obstacles) and not any(o.static for o in ref.obstacles)
    a, b = Episode(sc, EpisodeConfig("B125")), Episode(ref, EpisodeConfig("B125"))
    for step in (0, 7, 40):
        a.step_index = b.step_index = step
        for key, value in a.observation().items():
            assert np.array_equal(value, b.observation()[key]), (step, key)
        pa, pb = a.problem().obstacles, b.problem().obstacles
        assert np.array_equal(pa.poses, pb.poses) and np.array_equal(pa.dims, pb.dims)
        for x, y in zip(sc.obstacle_state(step), ref.obstacle_state(step)):
            assert np.array_equal(x, y)


def test_the_drivable_bounds_end_at_commonroads_own_road_boundary(shared_dir):
    """DEU_A9-1_1: the on-ramp (lanelet 48969) runs beside the carriageway (48967), border
    to border but not adjacent, until they merge. The lanelet union is drivable across that
    border all the way; CommonRoad's road boundary (what its solution checker and the judge
    test) walls off its last stretch. The planner's left bound ends wherever CommonRoad's
    wall stands, and only there (a lane change across it was judged off the road)."""
    from l2s.sim.commonroad_verdict import _quiet_import

    pycrcc, _, _, checker = _quiet_import()
    sc = load_commonroad(str(shared_dir / "scenarios" / "commonroad-pool" / "DEU_A9-1_1_T-1.xml"))
    cr = sc.commonroad.scenario
    road = checker._construct_boundary_checker(cr)
    border = cr.lanelet_network.find_lanelet_by_id(48969).left_vertices[1:-1]   # not its ends
    s, d = sc.path.to_curvilinear(border[:, 0], border[:, 1])
    left, _ = sc.road.at(sc.path, s)
    walled = np.array([road.collide(pycrcc.RectOBB(0.05, 0.05, 0.0, float(x), float(y)))
                       for x, y in border])
    assert walled.any() and not walled.all()
    assert np.all(np.abs(left[walled] - d[walled]) < 0.05)     # the wall is the bound
    assert np.all(left[~walled] > d[~walled] + 3.0)            # across the open border
