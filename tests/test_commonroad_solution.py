"""Solutions of real CommonRoad runs, judged by CommonRoad's own solution checker."""
import gc
import warnings

import numpy as np
import pytest

from l2s.core.vehicle import Vehicle
from l2s.planner.planner import Planner
from l2s.sim.commonroad_io import load_commonroad
from l2s.sim.commonroad_solution import export_solution, solution_object
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.evaluate import run_episode
from l2s.sim.generator import generate_scenario
from l2s.sim.scenario import CommonRoadSource

LOHMAR, FLENSBURG = "DEU_Lohmar-65_1_T-1.xml", "DEU_Flensburg-26_1_T-1.xml"


def load_with_source(path):
    """The scenario with its commonroad-io objects (filled here if the importer did not)."""
    sc = load_commonroad(str(path))
    if sc.commonroad is None:
        from commonroad.common.file_reader import CommonRoadFileReader

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cr, pps = CommonRoadFileReader(str(path)).open()
        pid = int(sc.meta["planning_problem_id"])
        t0 = int(pps.planning_problem_dict[pid].initial_state.time_step)
        sc.commonroad = CommonRoadSource(cr, pps, pid, t0)
    return sc


def judge(episode):
    """CommonRoad's verdict on the run's solution: (accepted, reason)."""
    from commonroad_dc.feasibility.solution_checker import valid_solution

    src = episode.scenario.commonroad
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ok, _ = valid_solution(src.scenario, src.problems, solution_object(episode))
        reason = "" if ok else "infeasible"
    except Exception as exc:        # every check but feasibility raises
        ok, reason = False, f"{type(exc).__name__}: {exc}"
    gc.collect()                    # drop the checker's pycrcc objects before the next run
    return bool(ok), reason


@pytest.mark.parametrize("name, setting", [(LOHMAR, "B800"), (FLENSBURG, "B800"),
                                           (FLENSBURG, "B125")])
def test_commonroad_accepts_the_solution_of_a_run_with_the_default_config(shared_dir, name,
                                                                           setting):
    sc = load_with_source(shared_dir / "scenarios" / "commonroad" / name)
    ep = run_episode(sc, EpisodeConfig(setting), Planner())
    assert ep.tracking == "ks" and ep.outcome == "success"
    ok, reason = judge(ep)
    assert ok, reason
    delta = np.array([row["delta"] for row in ep.ego_log])
    assert np.abs(np.diff(delta)).max() / sc.dt <= 0.4 + 1e-9


def test_a_point_model_run_of_the_same_file_is_refused(shared_dir):
    """The judge bites: the same file driven as l2s's point model (`perfect` tracking,
    steering from curvature) is not a solution CommonRoad accepts."""
    sc = load_with_source(shared_dir / "scenarios" / "commonroad" / LOHMAR)
    ep = run_episode(sc, EpisodeConfig("B800", tracking="perfect"), Planner())
    assert ep.outcome == "success"
    ok, _ = judge(ep)
    assert not ok


def test_the_solution_names_the_problem_and_starts_at_its_initial_time_step(shared_dir,
                                                                            tmp_path):
    from commonroad.common.solution import CommonRoadSolutionReader, VehicleModel, VehicleType

    sc = load_with_source(shared_dir / "scenarios" / "commonroad" / FLENSBURG)
    sc.commonroad.initial_time_step = 7           # as a file whose problem starts later
    ep = Episode(sc, EpisodeConfig("B125"))
    for _ in range(5):
        ep.run_cycle()
    sol = solution_object(ep)
    pps = sol.planning_problem_solutions[0]
    assert pps.planning_problem_id == sc.commonroad.problem_id
    assert (pps.vehicle_model, pps.vehicle_type) == (VehicleModel.KS, VehicleType.BMW_320i)
    assert str(sol.scenario_id) == str(sc.commonroad.scenario.scenario_id)
    steps = [s.time_step for s in pps.trajectory.state_list]
    assert steps == list(range(7, 7 + len(ep.ego_log)))
    first = pps.trajectory.state_list[0]
    assert np.allclose(first.position, [ep.ego_log[0]["x"], ep.ego_log[0]["y"]])
    assert first.steering_angle == 0.0
    last = pps.trajectory.state_list[-1]
    assert last.steering_angle == ep.ego_log[-1]["delta"]
    back = CommonRoadSolutionReader.open(export_solution(ep, str(tmp_path / "s.xml")))
    assert len(back.planning_problem_solutions[0].trajectory.state_list) == len(ep.ego_log)


def test_generated_scenarios_keep_the_point_model_and_the_default_vehicle():
    ep = Episode(generate_scenario("test", 0, 3), EpisodeConfig("B125"))
    assert ep.tracking == "perfect"
    assert ep.planner.config.vehicle == Vehicle() and ep.vehicle == Vehicle()
    assert "delta" not in ep.ego_log[0]


def test_commonroad_scenarios_plan_the_rear_axle_of_the_ks_vehicle(shared_dir):
    sc = load_with_source(shared_dir / "scenarios" / "commonroad" / LOHMAR)
    ep = Episode(sc, EpisodeConfig("B125"), Planner())
    veh = ep.planner.config.vehicle
    assert ep.tracking == "ks"
    assert veh.no_slip_offset == pytest.approx(1.4227, abs=1e-4)
    assert veh.kappa_dot_max < Vehicle().kappa_dot_max
    assert ep.planner.config.min_speed_for_curvature == 1.5
    # the executed footprint is the real one
    assert (ep.vehicle.length, ep.vehicle.width) == (4.508, 1.61)
    # the planner starts from the rear axle: it lies b behind the centre on Gamma's start
    s_rear = ep.frenet[0]
    s_centre, _ = sc.path.to_curvilinear(np.array([sc.ego.x]), np.array([sc.ego.y]))
    assert s_centre[0] - s_rear == pytest.approx(1.4227, abs=0.05)
