"""Fixed benchmark scenes (issue: planner benchmark): straight and curved two-lane roads.

Two 3.5 m lanes; Gamma is the centre of the right (ego) lane, so the drivable area is
-1.75 <= d <= 5.25. Ego at 10 m/s with d0 = 0.2 m. Obstacles (4.5 m x 1.8 m) relative to the
ego: a static car 30 m ahead in the ego lane, a car in the left lane 12 m ahead at 8 m/s,
one 70 m ahead in the left lane at 12 m/s, a parked car 55 m ahead at d = -1.2 m.
"""
from __future__ import annotations

import numpy as np

from l2s.core.geometry import RoadBounds, arc_polyline, poses_along, reference_path, straight_polyline
from l2s.planner.generation import time_grid
from l2s.planner.problem import FrenetState, Obstacles, PlanningProblem

LANE_WIDTH = 3.5
EGO_S = 10.0
CAR = (4.5, 1.8)
FOUR_OBSTACLES = (  # (s ahead of ego, d, speed)
    (30.0, 0.0, 0.0),
    (12.0, LANE_WIDTH, 8.0),
    (70.0, LANE_WIDTH, 12.0),
    (55.0, -1.2, 0.0),
)
SCENES = ("straight4", "curve4", "straight1")
BENCH_GOAL = (3.5, 9.0, 1.2)


def scene(name: str, horizon: float = 3.0, dt: float = 0.1) -> PlanningProblem:
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}")
    if name.startswith("curve"):
        path = reference_path(arc_polyline(200.0, 220.0, step=1.0))
    else:
        path = reference_path(straight_polyline(220.0))
    specs = FOUR_OBSTACLES if name.endswith("4") else FOUR_OBSTACLES[:1]
    t = time_grid(horizon, dt)
    poses = np.stack([poses_along(path, EGO_S + ds + v * t, d) for ds, d, v in specs])
    dims = np.tile(np.array(CAR), (len(specs), 1))
    return PlanningProblem(
        path=path, road=RoadBounds.constant(path, 1.5 * LANE_WIDTH, -0.5 * LANE_WIDTH),
        ego=FrenetState(s=EGO_S, s_dot=10.0, d=0.2), obstacles=Obstacles(poses, dims),
        desired_speed=10.0)
