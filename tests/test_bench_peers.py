"""`l2s bench peers`: the CommonRoad reactive planner driven closed-loop on a CommonRoad file
and judged by l2s's CommonRoadJudge, and the command that runs it beside l2s.

These tests need the `peers` extra (`make test` installs `.[dev,peers]`); without it they
fail, never skip: the benchmark is part of what CI checks.
"""
import json
import sys

import pytest

from l2s.cli import main
from l2s.core.outcomes import EPISODE_OUTCOMES
from l2s.sim.metrics import cr_success

# 2 s to the goal window's end, 4 obstacles: the shortest real file of the shared pool
SHORT = "DEU_Gar-1_1_T-1.xml"


@pytest.fixture(scope="module")
def short_file(shared_dir):
    path = shared_dir / "scenarios" / "commonroad-pool" / SHORT
    assert path.is_file(), path
    return str(path)


def test_reactive_planner_runs_closed_loop_with_commonroads_verdict(short_file):
    from l2s.tools.peers import load_peer

    peer = load_peer("reactive")
    row = peer.run_file(short_file)
    assert row["outcome"] in EPISODE_OUTCOMES, row
    assert row["cycles"] == len(row["runtime_ms"]) >= 1
    assert all(t > 0.0 for t in row["runtime_ms"])
    for key in ("cr_goal_reached", "cr_collision", "cr_offroad"):
        assert isinstance(row[key], bool), key
    # the run ended where CommonRoad's judge said so: its verdict and the outcome agree
    assert (row["outcome"] == "success") == cr_success(row)
    # the peer reaches this goal (deterministic: no sampling randomness in the peer) and
    # CommonRoad's solution checker accepts its executed states as a KS / BMW 320i solution
    assert row["outcome"] == "success" and row["cr_goal_step"] is not None
    assert row["cr_solution_valid"] is True, row["cr_solution_reason"]
    assert row["config"]["vehicle_type"] == 2 and row["config"]["horizon_s"] == 3.0
    assert row["planning_problem"] == 800 and row["time"] <= 2.0 + 1e-9


def test_cli_writes_both_planners_rows_and_resumes(short_file, tmp_path, capsys):
    out = tmp_path / "peers.json"
    # every 2nd step re-planned: half the cycles of the adapter test above (test time)
    argv = ["bench", "peers", "--scenario", short_file, "--settings", "B800",
            "--replan-steps", "2", "--json", str(out)]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert [t["planner"] for t in res["table"]] == ["l2s B800", "reactive"]
    assert {r["planner"] for r in res["rows"]} == {"l2s B800", "reactive"}
    assert all(r["file"] == SHORT for r in res["rows"])
    for t in res["table"]:
        assert t["files"] == 1 and t["driven"] == 1
        assert t["cycle_ms"]["median"] > 0.0 and t["cycles"] >= 1
    assert "cr_success_no_fallback" in res["table"][0]          # l2s: the strict metric
    assert res["ratios"]["reactive_over_l2s_B800_median"] > 0.0
    assert res["run"]["peer_version"] == "2025.1" and res["run"]["peer_config"]
    assert res["run"]["replan_steps"] == 2
    assert all(r["cycles"] <= 10 for r in res["rows"])           # 2 s, 2 steps per cycle
    jsonl = tmp_path / "peers.json.rows.jsonl"
    assert len(jsonl.read_text().splitlines()) == 2
    capsys.readouterr()
    assert main(argv) == 0                                       # resumed: nothing re-run
    assert capsys.readouterr().err.count("done before") == 2
    assert len(jsonl.read_text().splitlines()) == 2
    assert json.loads(out.read_text())["rows"] == res["rows"]


def test_missing_extra_is_a_clear_error_naming_the_install(short_file, tmp_path,
                                                           monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "commonroad_rp", None)     # import fails: not installed
    monkeypatch.delitem(sys.modules, "l2s.tools.peers.reactive", raising=False)
    out = tmp_path / "peers.json"
    rc = main(["bench", "peers", "--scenario", short_file, "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "pip install -e '.[peers]'" in err and "commonroad-reactive-planner==2025.1" in err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("extra, words", [
    (["--settings", "B800,XX9"], "--settings"),
    (["--settings", ""], "--settings"),
    (["--limit", "0"], "--limit"),
    (["--peer", "frenetix"], "--peer"),
    (["--replan-steps", "0"], "--replan-steps"),
])
def test_bad_arguments_name_the_argument(short_file, extra, words, capsys):
    assert main(["bench", "peers", "--scenario", short_file, *extra]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_scenario_is_required_and_checked(tmp_path, capsys):
    assert main(["bench", "peers"]) == 2
    assert "--scenario is required" in capsys.readouterr().err
    assert main(["bench", "peers", "--scenario", str(tmp_path)]) == 2
    assert "no CommonRoad .xml file" in capsys.readouterr().err
    assert main(["bench", "peers", "--scenario", str(tmp_path / "none.xml")]) == 2
    assert "--scenario: no file" in capsys.readouterr().err


# ---------------------------------------------------------------- l2s bench learning
def test_bench_learning_reports_compute_success_cost_and_clearance(short_file, tmp_path):
    """B800, B125 and RL on the shortest pool file, every 2nd step re-planned: the learned
    setting's compute includes the world model's inference, each line carries the strict
    metric, the candidates, the chosen cost and the clearance, and a rerun resumes."""
    out = tmp_path / "learning.json"
    argv = ["bench", "learning", "--scenario", short_file, "--settings", "B800,B125,RL",
            "--replan-steps", "2", "--json", str(out)]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    lines = {t["setting"]: t for t in res["learning"]}
    assert list(lines) == ["B800", "B125", "RL"] and res["ratios"] == {}
    assert {r["planner"] for r in res["rows"]} == {"l2s B800", "l2s B125", "l2s RL"}
    for name, t in lines.items():
        assert t["driven"] == 1 and t["cycles"] >= 1
        assert t["planner_ms"]["median"] > 0.0
        assert t["chosen_cost_mean"] is not None and t["clearance_m_mean"] > 0.0
        assert t["success_no_fallback"] <= t["success"] <= 1
    assert lines["B800"]["compute_over_B800"] == 1.0
    assert lines["B800"]["candidates_per_cycle_mean"] >= 800.0
    assert lines["B125"]["inference_ms"] is None
    rl = lines["RL"]
    assert rl["inference_ms"]["median"] > 0.0
    assert rl["compute_ms"]["median"] > rl["planner_ms"]["median"]
    assert rl["candidates_per_cycle_mean"] >= 1.0
    before = out.read_text()
    assert main(argv) == 0                                      # resumed: same rows, same table
    again = json.loads(out.read_text())
    assert again["learning"] == res["learning"] and len(before) > 0


def test_bench_learning_needs_a_scenario_and_good_settings(capsys):
    assert main(["bench", "learning"]) != 0
    assert "--scenario is required for bench learning" in capsys.readouterr().err
    assert main(["bench", "learning", "--scenario", "x.txt"]) != 0
    assert "--scenario" in capsys.readouterr().err
