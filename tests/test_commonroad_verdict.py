"""CommonRoad's own verdict on l2s's runs: the judge asks commonroad-io and the drivability
checker, and l2s's outcome must agree with it; a folder of files is a suite."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from l2s.cli import main
from l2s.planner.planner import Planner
from l2s.sim.commonroad_io import load_commonroad
from l2s.sim.commonroad_verdict import CommonRoadJudge
from l2s.sim.episode import EpisodeConfig
from l2s.sim.evaluate import commonroad_fields, run_episode
from l2s.sim.metrics import aggregate, cr_success
from l2s.world_model.checkpoints import default_checkpoint

SHARED = Path(__file__).resolve().parents[2] / "shared" / "scenarios"
LOHMAR = SHARED / "commonroad" / "DEU_Lohmar-65_1_T-1.xml"


@pytest.fixture(scope="module")
def lohmar_run():
    ep = run_episode(load_commonroad(str(LOHMAR)), EpisodeConfig("B125"), Planner())
    fields = commonroad_fields(ep)
    return ep, fields


def test_a_commonroad_run_is_judged_by_commonroad_and_its_solution_is_accepted(lohmar_run):
    ep, fields = lohmar_run
    assert ep.outcome == "success"
    assert fields["cr_goal_reached"] and not fields["cr_collision"] and not fields["cr_offroad"]
    # the run ended at the first step CommonRoad's goal test accepts
    assert fields["cr_goal_step"] == ep.scenario.commonroad.initial_time_step + ep.step_index
    assert fields["cr_solution_valid"] is True, fields["cr_solution_reason"]
    assert fields["planning_problem"] == ep.scenario.commonroad.problem_id


def test_the_judge_sees_a_collision_and_leaving_the_road(lohmar_run):
    ep, _ = lohmar_run
    src = ep.scenario.commonroad
    judge = CommonRoadJudge(src, ep.vehicle)
    ob = src.scenario.dynamic_obstacles[0]
    k = 5
    st = ob.state_at_time(src.initial_time_step + k)
    on_obstacle = {"x": st.position[0], "y": st.position[1], "psi": st.orientation, "v": 5.0}
    assert judge.collides(k, on_obstacle)
    # beside the road: 6 m outside the union of the lanelets (CommonRoad's triangulated
    # boundary fills a band around the road; far away counts as nowhere)
    from shapely.ops import unary_union

    road = unary_union([ll.polygon.shapely_object for ll in src.scenario.lanelet_network.lanelets])
    outer = road.buffer(6.0).exterior if road.geom_type == "Polygon" else \
        max(road.buffer(6.0).geoms, key=lambda g: g.area).exterior
    px, py = outer.interpolate(0.3, normalized=True).coords[0]
    beside = {"x": px, "y": py, "psi": 0.0, "v": 5.0}
    assert judge.off_road(k, beside) and not judge.collides(k, beside)
    rows = [dict(r) for r in ep.ego_log[:k]] + [on_obstacle]
    verdict = judge.verdict(rows)
    assert verdict["cr_collision"] and not cr_success(verdict)
    judge.close()


def test_strict_success_counts_a_fallback_cycle_as_failure():
    row = {"outcome": "success", "cycles": 10, "candidates": 10, "runtime_ms": [1.0],
           "counts": {c: 0 for c in ("feasible", "invalid", "kinematic", "boundary", "obstacle")},
           "min_obstacle_distance_m": 1.0}
    agg = aggregate("B125", [dict(row, fallback_cycles=0), dict(row, fallback_cycles=1),
                             dict(row, outcome="timelimit", fallback_cycles=0)])
    assert agg["success_rate"] == pytest.approx(2 / 3)
    assert agg["success_rate_no_fallback"] == pytest.approx(1 / 3)


def test_a_folder_is_a_resumable_suite_with_commonroad_verdicts(tmp_path, capsys):
    folder = tmp_path / "files"
    folder.mkdir()
    shutil.copy(LOHMAR, folder / LOHMAR.name)
    (folder / "broken.xml").write_text("<commonRoad><nonsense/></commonRoad>")
    out, sols = tmp_path / "eval.json", tmp_path / "solutions"
    args = ["eval", "--setting", "B125", "--scenario", str(folder), "--json", str(out),
            "--solutions", str(sols), "--quiet"]
    assert main(args) == 0
    res = json.loads(out.read_text())
    rows = {r["scenario"] if r["outcome"] == "refused" else r["file"]: r
            for r in res["episodes_detail"]}
    assert rows["broken.xml"]["outcome"] == "refused" and rows["broken.xml"]["reason"]
    lohmar = rows[LOHMAR.name]
    for key in ("cr_goal_reached", "cr_collision", "cr_offroad", "cr_solution_valid",
                "planning_problem", "outcome", "reason"):
        assert key in lohmar
    table = res["commonroad"]
    assert (table["files"], table["imported"], table["refused"]) == (2, 1, 1)
    assert table["verdict_agrees"] == 1 and table["solutions_valid"] == table["solutions_checked"]
    written = list(sols.glob("*.xml"))
    assert len(written) == (1 if lohmar["cr_solution_valid"] is not None else 0)
    # resumed: nothing is driven again, the same table comes out
    lines = Path(f"{out}.episodes.jsonl").read_text().splitlines()
    assert main(args) == 0
    assert Path(f"{out}.episodes.jsonl").read_text().splitlines() == lines
    assert json.loads(out.read_text())["commonroad"] == table
    capsys.readouterr()


def test_a_folder_without_commonroad_files_is_a_clear_error(tmp_path, capsys):
    assert main(["eval", "--setting", "B125", "--scenario", str(tmp_path), "--quiet"]) == 2
    assert "no CommonRoad .xml file" in capsys.readouterr().err


def test_the_verdict_is_reproducible(lohmar_run):
    ep, fields = lohmar_run
    again = run_episode(load_commonroad(str(LOHMAR)), EpisodeConfig("B125"), Planner())
    assert again.outcome == ep.outcome
    assert np.allclose([r["x"] for r in again.ego_log], [r["x"] for r in ep.ego_log])
    assert commonroad_fields(again) == fields


POOL = SHARED / "commonroad-pool"


@pytest.mark.parametrize("name", ["USA_US101-26_2_T-1.xml", "RUS_Bicycle-8_2_T-1.xml",
                                  "CHN_Sha-12_1_T-1.xml"])
def test_on_pool_files_l2s_outcome_equals_commonroads_verdict(name):
    """The CI share of the pool (the whole pool: `l2s eval --scenario DIR`, docs)."""
    ep = run_episode(load_commonroad(str(POOL / name)), EpisodeConfig("B125"), Planner())
    fields = commonroad_fields(ep)
    assert (ep.outcome == "success") == cr_success(fields)
    assert (ep.outcome == "collision") == fields["cr_collision"]
    domain_exit = ep.reason.startswith("left the reference path")
    assert (ep.outcome == "boundary" and not domain_exit) == fields["cr_offroad"]
    if cr_success(fields):
        assert fields["cr_solution_valid"] is True, fields["cr_solution_reason"]


SHARED_FILES = ["DEU_Lohmar-65_1_T-1.xml", "DEU_Flensburg-26_1_T-1.xml"]


# the shipped agent of CommonRoad files (checkpoints/real; test_shipped_checkpoint.py)
REAL_TRAFFIC_CHECKPOINT = default_checkpoint("commonroad")


@pytest.fixture(scope="module")
def real_traffic_proposer():
    from l2s.world_model.inference import load_proposer

    return load_proposer(REAL_TRAFFIC_CHECKPOINT, "cpu")


@pytest.mark.parametrize("name,setting", [(n, s) for n in SHARED_FILES
                                          for s in ("B125", "RL", "RL2", "RLA")
                                          if (n, s) != (SHARED_FILES[0], "B125")])
def test_both_shared_files_reach_the_goal_in_every_setting(name, setting, real_traffic_proposer):
    """B800 on both: test_commonroad.py; B125 on Lohmar: `lohmar_run`. The oracle is
    CommonRoad's verdict and its solution checker; RL settings use the agent for real traffic
    (checkpoints/real, in the scene's domain; docs/world_model.md) with its proposal within
    reach. The synthetic suite's agent, driving its own proposals there, slows Lohmar's RL run
    to 4 m/s and runs out of time (docs/commonroad.md, "The proposal within reach")."""
    from l2s.world_model.checkpoints import agent_domain_of

    rl = setting.startswith("RL")
    config = EpisodeConfig(setting, agent_domain=agent_domain_of(REAL_TRAFFIC_CHECKPOINT)
                           if rl else "paper")
    ep = run_episode(load_commonroad(str(SHARED / "commonroad" / name)), config, Planner(),
                     real_traffic_proposer if rl else None)
    fields = commonroad_fields(ep)
    assert ep.outcome == "success" and cr_success(fields), (ep.outcome, ep.reason)
    assert fields["cr_solution_valid"] is True, fields["cr_solution_reason"]
