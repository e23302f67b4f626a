"""The CommonRoad reactive planner (PyPI commonroad-reactive-planner 2025.1, Frenet sampling)
driven closed-loop on a CommonRoad file, judged by l2s's `CommonRoadJudge`.

Written against the planner's public API only (`ReactivePlannerConfiguration`,
`ReactivePlanner`: `set_reference_path`, `set_desired_velocity`, `plan`, `reset`,
`record_state_and_input`; `create_initial_ref_path` / `create_coordinate_system` for its
reference path): the cycle its documentation describes, with these choices, so that the run
matches what l2s does on the same file:
- the planning problem is the one `l2s eval --planning-problem` would drive (default: the
  file's first by id), read through l2s's safe XML reader;
- it re-plans every `replan_steps` steps (default 1: every 0.1 s step, as l2s does; the
  peer's own default is 3) and the executed states are its planned ones (it plans
  kinematically checked trajectories of its own rear-axle model; no tracking controller);
- vehicle: CommonRoad vehicle type 2 (BMW 320i, the car l2s exports), its parameters loaded
  from CommonRoad's vehicle models by the peer's own `update_vehicle_config`;
- everything else is the package's default configuration (6 s horizon, sampling levels,
  cost function, desired speed from the goal), except its logging (off) and
  `debug.multiproc` (off by default here: its default forks 6 worker processes every
  cycle, which on a 2-core machine costs more than it saves; `multiproc=True` restores it);
- the run ends at the first executed step that CommonRoad's judge calls a collision
  (drivability checker, the file's obstacles), off-road (its road-boundary checker) or goal
  reached (`GoalRegion.is_reached`), in that order as in an l2s episode; or when the planner
  returns no trajectory or raises (planner_failure); or at the time limit (the latest goal
  time window's end, l2s's rule).
Per-cycle time is the wall time of `set_desired_velocity` + `plan()` (perf_counter); the
state hand-over (`reset`) and the judge are outside it, as the simulator is for l2s.
A CommonRoad success is then handed to `valid_solution` as a KS / BMW 320i solution of the
executed states (centre positions, the peer's steering angles).
"""
from __future__ import annotations

import copy
import logging
import math
import os
import time
import warnings

import numpy as np
# the peer's public API (this module is imported only once the package is known to be there:
# l2s.tools.peers.load_peer), at import so that no run's setup time includes it
from commonroad_rp.reactive_planner import ReactivePlanner
from commonroad_rp.utility.config import ReactivePlannerConfiguration
from commonroad_rp.utility.utils_coordinate_system import (create_coordinate_system,
                                                            create_initial_ref_path)

NAME = "reactive"
HORIZON_S = 3.0        # l2s's planning horizon (PlannerConfig.horizon); the peer's own
                       # configurations/defaults/planning.yaml has 30 steps = 3 s too
DISTRIBUTION = "commonroad-reactive-planner"


def version() -> str:
    from importlib.metadata import version as dist_version

    return dist_version(DISTRIBUTION)


def build_config(cr, problem, multiproc: bool = False, horizon_s: float = HORIZON_S):
    """The peer's configuration for one planning problem: its defaults, BMW 320i, dt of the
    file, the horizon, quiet."""

    config = ReactivePlannerConfiguration()
    config.vehicle.id_type_vehicle = 2
    config.vehicle.update_vehicle_config({})     # parameters of vehicle type 2 (BMW 320i)
    config.planning.dt = float(cr.dt)
    config.planning.time_steps_computation = int(round(float(horizon_s) / float(cr.dt)))
    config.planning.__post_init__()              # planning horizon follows dt
    config.planning.replanning_frequency = 1
    config.debug.logging_level = "CRITICAL"
    config.debug.multiproc = bool(multiproc)
    config.debug.show_plots = config.debug.save_plots = False
    config.update(scenario=cr, planning_problem=problem)
    return config


def config_summary(config) -> dict:
    """What the peer planned with (recorded in the benchmark's JSON)."""
    v, p, s = config.vehicle, config.planning, config.sampling
    return {"vehicle_type": int(v.id_type_vehicle), "length": float(v.length),
            "width": float(v.width), "wheelbase": float(v.wheelbase),
            "a_max": float(v.a_max), "delta_max": float(v.delta_max),
            "v_delta_max": float(v.v_delta_max), "dt": float(p.dt),
            "horizon_steps": int(p.time_steps_computation),
            "horizon_s": float(p.planning_horizon),
            "constraints": list(p.constraints_to_check),
            "sampling_levels": int(s.num_sampling_levels), "t_min": float(s.t_min),
            "d_range": [float(s.d_min), float(s.d_max)],
            "longitudinal_mode": str(s.longitudinal_mode),
            "multiproc": bool(config.debug.multiproc)}


def _row(state, wb_rear: float) -> dict:
    """A peer state (rear-axle position) as the centre row the judge reads."""
    psi = float(state.orientation)
    return {"x": float(state.position[0]) + wb_rear * math.cos(psi),
            "y": float(state.position[1]) + wb_rear * math.sin(psi),
            "psi": psi, "v": float(state.velocity), "a": float(state.acceleration or 0.0),
            "delta": float(state.steering_angle)}


def time_limit_steps(problem) -> int:
    """Steps from the initial state to the latest goal time window's end (l2s's limit)."""
    t0 = int(problem.initial_state.time_step)
    return max(int(st.time_step.end) for st in problem.goal.state_list) - t0


def run_file(path: str, planning_problem: int | None = None, replan_steps: int = 1,
             multiproc: bool = False, horizon_s: float = HORIZON_S,
             max_steps: int | None = None) -> dict:
    """Drive the reactive planner on one CommonRoad file; one result row (l2s's row keys
    where they mean the same: outcome, reason, cycles, time, runtime_ms, cr_*)."""
    from l2s.sim.commonroad_io import choose_problem, read_commonroad_bytes
    from l2s.sim.commonroad_verdict import CommonRoadJudge
    from l2s.sim.ks_model import ks_vehicle
    from l2s.sim.metrics import cr_success
    from l2s.sim.scenario import CommonRoadSource, ScenarioError

    if not 1 <= int(replan_steps) <= 10:
        raise ValueError(f"replan_steps must be in [1, 10], got {replan_steps}")
    name = os.path.basename(path)
    row = {"scenario": name, "file": name, "planner": NAME, "setting": NAME}
    try:
        with open(path, "rb") as fh:
            cr, pps = read_commonroad_bytes(fh.read(), name)
        pid = choose_problem(pps, planning_problem, name)
    except (OSError, ScenarioError) as exc:
        return {**row, "outcome": "refused", "reason": str(exc), "refusal": "unreadable"}
    problem = pps.planning_problem_dict[pid]
    t0 = int(problem.initial_state.time_step)
    row.update(scenario=str(cr.scenario_id), planning_problem=int(pid))
    judge = CommonRoadJudge(CommonRoadSource(cr, pps, int(pid), t0), ks_vehicle())
    n_max = time_limit_steps(problem)
    t_setup = time.perf_counter()
    try:
        planner, config = _setup(cr, copy.deepcopy(problem), multiproc, horizon_s)
    except Exception as exc:  # noqa: BLE001 - the peer raises many types on maps it cannot use
        judge.close()
        return {**row, "outcome": "refused",
                "reason": f"{NAME} setup: {type(exc).__name__}: {exc}"[:300],
                "refusal": f"{NAME} setup: {type(exc).__name__}"}
    setup_ms = (time.perf_counter() - t_setup) * 1e3
    wb_rear = float(config.vehicle.wb_rear_axle)
    init = problem.initial_state
    rows = [{"x": float(init.position[0]), "y": float(init.position[1]),
             "psi": float(init.orientation), "v": float(init.velocity),
             "a": float(getattr(init, "acceleration", 0.0) or 0.0),
             "delta": float(planner.x_0.steering_angle)}]
    runtimes: list[float] = []
    outcome, reason, step = None, "", 0
    planner.record_state_and_input(planner.x_0)
    while outcome is None:
        try:
            t_plan = time.perf_counter()
            planner.set_desired_velocity(current_speed=planner.x_0.velocity)
            optimal = planner.plan()
            runtimes.append((time.perf_counter() - t_plan) * 1e3)
        except Exception as exc:  # noqa: BLE001 - e.g. the state leaves its coordinate system
            runtimes.append((time.perf_counter() - t_plan) * 1e3)
            outcome, reason = "planner_failure", f"plan() raised {type(exc).__name__}: {exc}"
            break
        if optimal is None:
            outcome, reason = "planner_failure", "no feasible trajectory at any sampling level"
            break
        states, lon, lat = optimal[0].state_list, optimal[1], optimal[2]
        for j in range(1, min(int(replan_steps), len(states) - 1) + 1):
            step += 1
            r = _row(states[j], wb_rear)
            rows.append(r)
            if judge.collides(step, r):
                outcome = "collision"
            elif judge.off_road(step, r):
                outcome = "boundary"
            elif judge.goal_reached(step, r):
                outcome = "success"
            elif step >= n_max:
                outcome = "timelimit"
            state = copy.copy(states[j])
            planner.record_state_and_input(state)
            planner.reset(initial_state_cart=state, initial_state_curv=(lon[j], lat[j]),
                          collision_checker=planner.collision_checker,
                          coordinate_system=planner.coordinate_system)
            if outcome is not None:
                break
    verdict = judge.verdict(rows)
    if cr_success(verdict):
        verdict.update(judge.check_solution(solution_of(cr, int(pid), judge, rows)))
    judge.close()
    row.update({"outcome": outcome, "reason": reason, "cycles": len(runtimes),
                "time": round(step * float(cr.dt), 3), "setup_ms": round(setup_ms, 2),
                "runtime_ms": [round(t, 4) for t in runtimes], **verdict,
                "config": config_summary(config)})
    return row


def _setup(cr, problem, multiproc: bool, horizon_s: float):
    """The planner with its reference path (the peer's own route and reference-path
    planning) and collision checker (built by its constructor from the scenario)."""
    logging.getLogger("RP_LOGGER").setLevel(logging.CRITICAL)
    config = build_config(cr, problem, multiproc, horizon_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_path = create_initial_ref_path(cr.lanelet_network, problem)
        cosys = create_coordinate_system(np.asarray(ref_path, float))
        planner = ReactivePlanner(config)
    planner.set_reference_path(coordinate_system=cosys)
    return planner, config


def solution_of(cr, pid: int, judge, rows: list[dict]):
    """The executed states as a commonroad-io Solution (KS model, BMW 320i, JB1)."""
    from commonroad.common.solution import (CostFunction, PlanningProblemSolution, Solution,
                                            VehicleModel, VehicleType)

    pps = PlanningProblemSolution(planning_problem_id=pid, vehicle_type=VehicleType.BMW_320i,
                                  vehicle_model=VehicleModel.KS, cost_function=CostFunction.JB1,
                                  trajectory=judge.trajectory(rows))
    return Solution(cr.scenario_id, [pps])
