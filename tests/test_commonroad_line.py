"""Gamma's line through a map's corners (l2s/sim/commonroad_line.py): the smoothest line the
route's lanelets allow, and what it buys on a real corner."""
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import shapely
from scipy.optimize import lsq_linear
from shapely.geometry import LineString

from l2s.core.geometry import reference_path
from l2s.planner.planner import Planner
from l2s.sim import ks_model
from l2s.sim.commonroad_io import load_commonroad
from l2s.sim.commonroad_line import (LINE_CLEARANCE_M, START_PIN_M, box_least_squares,
                                     smoothest_line)
from l2s.sim.episode import EpisodeConfig
from l2s.sim.evaluate import commonroad_fields, run_episode

POOL = Path(__file__).resolve().parents[2] / "shared" / "scenarios" / "commonroad-pool"


def corner(radius: float = 4.0, leg: float = 40.0) -> np.ndarray:
    """A lanelet-style centreline: straight east, a quarter circle to the left, straight
    north (a step in curvature at both ends of the arc)."""
    east = np.column_stack([np.linspace(-leg, 0.0, 81), np.zeros(81)])
    phi = np.linspace(-np.pi / 2, 0.0, 30)[1:]
    arc = np.column_stack([radius * np.cos(phi), radius + radius * np.sin(phi)])
    north = np.column_stack([np.full(80, radius), radius + np.linspace(0.5, leg, 80)])
    return np.vstack([east, arc, north])


def lane(centre: np.ndarray, width: float):
    return LineString(centre).buffer(width / 2, cap_style="flat", join_style="round")


def max_rate(points: np.ndarray) -> float:
    g = reference_path(points)
    inner = (g.s > 5.0) & (g.s < g.s[-1] - 5.0)
    return float(np.abs(g.dkappa[inner]).max())


def test_a_straight_lane_keeps_its_centre():
    centre = np.column_stack([np.linspace(0, 100, 11), np.full(11, 3.0)])
    line = smoothest_line(centre, lane(centre, 6.0), start_xy=(10.0, 3.0))
    assert np.abs(line[:, 1] - 3.0).max() < 1e-6
    assert line[0, 0] == pytest.approx(0.0) and line[-1, 0] == pytest.approx(100.0)


def test_a_corner_in_a_wide_lane_gets_a_gentler_line_that_keeps_its_clearance():
    centre = corner()
    area = lane(centre, 6.0)
    start = (-30.0, 0.0)
    line = smoothest_line(centre, area, start_xy=start)
    assert max_rate(line) < 0.5 * max_rate(centre)
    # every point of the line keeps the clearance to the lane's edges (away from the
    # lane's two flat ends, which the line starts and ends on)
    inner = line[(line[:, 0] > -38.0) & (line[:, 1] < 42.0)]
    clear = shapely.distance(shapely.points(inner), area.boundary)
    assert np.all(shapely.contains_xy(area, inner[:, 0], inner[:, 1]))
    assert clear.min() >= LINE_CLEARANCE_M - 1e-3
    # at the ego's start the line is the lane's centre
    near = np.hypot(line[:, 0] - start[0], line[:, 1] - start[1]) <= START_PIN_M
    assert near.any() and np.abs(line[near, 1]).max() < 1e-6


def test_a_line_shorter_than_a_corner_s_reach_is_cut_too():
    """A route of 16 m (fewer points than CORNER_REACH_M spans on both sides of a corner)."""
    centre = corner(radius=4.0, leg=5.0)
    line = smoothest_line(centre, lane(centre, 6.0))
    assert line.shape[1] == 2 and np.all(np.isfinite(line))
    assert max_rate(line) < max_rate(centre)


def test_a_lane_with_no_room_beside_the_car_keeps_its_centre():
    centre = corner()
    line = smoothest_line(centre, lane(centre, 2 * LINE_CLEARANCE_M - 0.05),
                          start_xy=(-30.0, 0.0))
    g = reference_path(centre, spacing=0.5, extension_m=0.0)
    _, d = g.to_curvilinear(line[:, 0], line[:, 1])
    # within a centimetre: Gamma's own 1 m smoothing sits millimetres inside the corner, and
    # that much room on the outside may be used
    assert np.abs(d).max() < 0.01


def test_the_box_least_squares_finds_the_bounded_optimum():
    rng = np.random.default_rng(3)
    n = 40
    a = (sp.random(n + 20, n, density=0.2, random_state=4) + sp.eye(n + 20, n)).tocsr()
    b = rng.normal(size=n + 20)
    lo, hi = np.full(n, -0.3), np.full(n, 0.2)
    lo[:5] = hi[:5] = 0.0
    x = box_least_squares(a, b, lo, hi)
    ref = lsq_linear(a, b, bounds=(lo, np.maximum(hi, lo + 1e-12)), tol=1e-12).x
    assert np.all((x >= lo) & (x <= hi))
    cost = lambda e: float(np.sum((a @ e - b) ** 2))  # noqa: E731
    assert cost(x) <= cost(ref) * (1 + 1e-5) + 1e-9


def test_a_junction_corner_is_taken_fast_enough_to_reach_its_goal():
    """DEU_Muc-3_1: an 11 m/s car turns left in a junction and must be 25 m on within 5 s.
    On the lanelet's centre Gamma's curvature rose 0.19 1/m within 3 m (corner cap 3.4 m/s):
    the car crawled round and ran out of time. On the line it reaches the goal by
    CommonRoad's own verdict (holding its last plan on some cycles of the corner entry)."""
    sc = load_commonroad(str(POOL / "DEU_Muc-3_1_T-1.xml"))
    caps = ks_model.corner_speeds(sc.path, ks_model.CORNER_KAPPA_DOT)
    route = (sc.path.s >= 20.0) & (sc.path.s <= sc.goal.s_hi)
    assert caps[route].min() > 6.0
    ep = run_episode(sc, EpisodeConfig("B800"), Planner())
    fields = commonroad_fields(ep)
    assert ep.outcome == "success" and fields["cr_goal_reached"], ep.outcome
    assert not fields["cr_collision"] and not fields["cr_offroad"]
    assert fields["cr_solution_valid"] is True, fields["cr_solution_reason"]
