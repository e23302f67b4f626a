"""A driven run as a CommonRoad solution (KS model, BMW 320i), the form CommonRoad judges.

The states are the EXECUTED ones: with `ks` tracking (the default for CommonRoad scenarios)
they are the states of CommonRoad's own KS model as `l2s.sim.ks_model` drove it, so the
solution checker (`commonroad_dc.feasibility.solution_checker.valid_solution`) can rebuild
every 0.1 s transition from one admissible input. KSState fields: time step
`initial_time_step + k` for episode step k, position = vehicle centre (the checker moves it
to the rear axle itself), steering angle = the KS `delta`, velocity, orientation = body
heading. A run executed without the KS model (`perfect` / `single_track`, generated
scenarios) exports atan(wheelbase * kappa) as its steering angle; CommonRoad may refuse it.

The planning problem id and the scenario id come from the CommonRoad objects the scenario
was imported from (`Scenario.commonroad`); a scenario without them uses
`meta["planning_problem_id"]` (default 1) and its name as a benchmark id.
"""
from __future__ import annotations

import math
import os

import numpy as np


def _steering_angle(row: dict, wheelbase: float) -> float:
    if "delta" in row:
        return float(row["delta"])
    return float(math.atan(wheelbase * row.get("kappa", 0.0)))


def ks_state(row: dict, time_step: int, wheelbase: float):
    """One executed state (an episode log row) as the KSState CommonRoad judges and solution
    files carry: centre position, steering angle, speed, heading."""
    from commonroad.scenario.state import KSState

    return KSState(time_step=int(time_step),
                   position=np.array([float(row["x"]), float(row["y"])]),
                   steering_angle=_steering_angle(row, wheelbase), velocity=float(row["v"]),
                   orientation=float(row["psi"]))


def solution_states(episode) -> list:
    """The episode's executed states as CommonRoad KSStates (index 0 = the initial state)."""
    source = episode.scenario.commonroad
    t0 = int(source.initial_time_step) if source is not None else 0
    wb = episode.vehicle.wheelbase
    return [ks_state(row, t0 + k, wb) for k, row in enumerate(episode.ego_log)]


def _scenario_id(scenario):
    from commonroad.scenario.scenario import ScenarioID

    if scenario.commonroad is not None:
        return scenario.commonroad.scenario.scenario_id
    try:
        return ScenarioID.from_benchmark_id(scenario.name, "2020a")
    except Exception:       # a generated scenario's name is no benchmark id
        return ScenarioID(country_id="ZAM", map_name="L2s", map_id=1)


def planning_problem_id(scenario) -> int:
    if scenario.commonroad is not None:
        return int(scenario.commonroad.problem_id)
    return int(scenario.meta.get("planning_problem_id", 1))


def solution_object(episode):
    """The run as a commonroad-io `Solution` (what `valid_solution` takes; no file needed)."""
    from commonroad.common.solution import (CostFunction, PlanningProblemSolution, Solution,
                                            VehicleModel, VehicleType)
    from commonroad.scenario.trajectory import Trajectory

    states = solution_states(episode)
    pps = PlanningProblemSolution(planning_problem_id=planning_problem_id(episode.scenario),
                                  vehicle_type=VehicleType.BMW_320i,
                                  vehicle_model=VehicleModel.KS, cost_function=CostFunction.JB1,
                                  trajectory=Trajectory(states[0].time_step, states))
    return Solution(_scenario_id(episode.scenario), [pps])


def write_solution(solution, path: str) -> str:
    """Write a commonroad `Solution` to `path` (overwriting it); returns `path`."""
    from commonroad.common.solution import CommonRoadSolutionWriter

    out_dir, fname = os.path.split(os.path.abspath(path))
    CommonRoadSolutionWriter(solution).write_to_file(output_path=out_dir, filename=fname,
                                                     overwrite=True)
    return path


def export_solution(episode, path: str) -> str:
    """Write the run's solution file to `path` (overwriting it); returns `path`."""
    return write_solution(solution_object(episode), path)
