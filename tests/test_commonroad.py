import numpy as np
import pytest

from l2s.planner.planner import Planner
from l2s.sim.commonroad_io import (export_commonroad, export_solution,
                                              load_commonroad, load_commonroad_bytes)
from l2s.sim.episode import EpisodeConfig
from l2s.sim.evaluate import run_episode
from l2s.sim.generator import generate_scenario
from l2s.sim.scenario import ScenarioError

FILES = ["DEU_Lohmar-65_1_T-1.xml", "DEU_Flensburg-26_1_T-1.xml"]


@pytest.mark.parametrize("name", FILES)
def test_shared_commonroad_scenarios_are_driven_to_the_goal_by_b800(shared_dir, name):
    sc = load_commonroad(str(shared_dir / "scenarios" / "commonroad" / name))
    assert len(sc.obstacles) > 10 and sc.goal.t_lo > 0
    ep = run_episode(sc, EpisodeConfig("B800"), Planner())
    assert ep.outcome == "success"
    assert ep.min_obstacle_distance > 0


def test_export_import_round_trip_preserves_the_scenario(tmp_path):
    sc = generate_scenario("test", 0, 5)
    path = tmp_path / "s.xml"
    export_commonroad(sc, str(path))
    back = load_commonroad(str(path))
    assert back.dt == sc.dt and back.time_limit == pytest.approx(sc.time_limit)
    # CommonRoad XML stores 4 decimals
    assert (back.ego.x, back.ego.y, back.ego.v) == pytest.approx((sc.ego.x, sc.ego.y, sc.ego.v),
                                                                 abs=1e-3)
    assert back.ego.psi == pytest.approx(sc.ego.psi, abs=1e-3)
    assert len(back.obstacles) == len(sc.obstacles)
    for a, b in zip(sorted(sc.obstacles, key=lambda o: o.id), sorted(back.obstacles, key=lambda o: o.id)):
        assert (a.length, a.width) == pytest.approx((b.length, b.width))
        n = 50
        assert np.allclose(a.poses[:n, :2], b.poses[:n, :2], atol=1e-3)
    # same road surface and the goal region in the same place (Gamma is re-derived by routing)
    assert sum(l.polygon().area for l in back.lanes) == pytest.approx(
        sum(l.polygon().area for l in sc.lanes), rel=1e-3)
    gx, gy = sc.path.to_cartesian(np.array([sc.goal.s_lo, sc.goal.s_hi]), np.zeros(2))
    s_back, d_back = back.path.to_curvilinear(gx, gy)
    assert np.all(np.abs(d_back) < 0.5)
    assert s_back == pytest.approx([back.goal.s_lo, back.goal.s_hi], abs=1.0)
    # the re-imported scenario is drivable
    assert run_episode(back, EpisodeConfig("B800"), Planner()).outcome == "success"


def test_driven_run_exports_as_a_commonroad_solution(shared_dir, tmp_path):
    from commonroad.common.solution import CommonRoadSolutionReader

    sc = load_commonroad(str(shared_dir / "scenarios" / "commonroad" / FILES[1]))
    ep = run_episode(sc, EpisodeConfig("B125"), Planner())
    out = export_solution(ep, str(tmp_path / "solution.xml"))
    sol = CommonRoadSolutionReader.open(out)
    traj = sol.planning_problem_solutions[0].trajectory
    assert len(traj.state_list) == len(ep.ego_log)
    assert str(sol.scenario_id) == sc.name
    # the solution answers the file's own planning problem (CommonRoad matches by id)
    assert sol.planning_problem_solutions[0].planning_problem_id == 123


BROKEN = b"<commonRoad><lanelet id='1'><leftBound>"
NO_PROBLEM = b"""<?xml version='1.0' encoding='UTF-8'?>
<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" author="x" affiliation="x" source="x" benchmarkID="ZAM_Test-1_1_T-1" date="2020-01-01">
<location><geoNameId>-999</geoNameId><gpsLatitude>999</gpsLatitude><gpsLongitude>999</gpsLongitude></location>
<scenarioTags/>
</commonRoad>"""
XXE = b"""<?xml version="1.0"?>
<!DOCTYPE commonRoad [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<commonRoad>&xxe;</commonRoad>"""
LAUGHS = b"""<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<commonRoad>&lol3;</commonRoad>"""


@pytest.mark.parametrize("data, reason", [
    (BROKEN, "not well-formed"), (NO_PROBLEM, "no planning problem"),
    (XXE, "unsafe XML"), (LAUGHS, "unsafe XML"), (b"<other/>", "not a CommonRoad document"),
])
def test_unusable_files_name_the_file_and_the_reason(data, reason):
    with pytest.raises(ScenarioError, match=reason) as exc:
        load_commonroad_bytes(data, "bad.xml")
    assert str(exc.value).startswith("bad.xml:")


def test_no_route_to_the_goal_is_reported(shared_dir, tmp_path):
    text = (shared_dir / "scenarios" / "commonroad" / FILES[0]).read_text()
    # point the goal at a lanelet the ego cannot reach (driving against its direction)
    text = text.replace('<lanelet ref="25"/>', '<lanelet ref="343"/>')
    with pytest.raises(ScenarioError, match="no route"):
        load_commonroad_bytes(text.encode(), "lohmar_unreachable.xml")


@pytest.mark.parametrize("old, new, reason", [
    ('timeStepSize="0.1"', 'timeStepSize="0.2"', "timeStepSize is 0.2"),
    ('timeStepSize="0.1"', 'timeStepSize="-0.1"', "timeStepSize is -0.1"),
    ("<intervalEnd>100</intervalEnd>", "<intervalEnd>1000000</intervalEnd>",
     "goal time window ends at 100000 s"),
    ("<exact>9.9372679</exact>", "<exact>-5.0</exact>", "initial state velocity is -5.0"),
])
def test_scenarios_l2s_cannot_run_faithfully_are_refused(shared_dir, old, new, reason):
    """A different time step would be simulated wrongly, a huge goal window would allocate
    per-step tables for it, a negative speed would mean reversing: each is a clear error."""
    text = (shared_dir / "scenarios" / "commonroad" / FILES[0]).read_text()
    assert old in text
    with pytest.raises(ScenarioError, match=reason) as exc:
        load_commonroad_bytes(text.replace(old, new, 1).encode(), "edited.xml")
    assert str(exc.value).startswith("edited.xml:")
