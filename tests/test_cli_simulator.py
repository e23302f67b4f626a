import json
import subprocess
import sys

import pytest

from l2s.cli import main


def test_eval_suite_json(tmp_path):
    out = tmp_path / "eval.json"
    assert main(["eval", "--setting", "B125", "--suite", "test", "--n", "2", "--seed", "0",
                 "--json", str(out), "--quiet"]) == 0
    res = json.loads(out.read_text())
    assert res["setting"] == "B125" and res["episodes"] == 2
    assert res["samples_per_cycle"] == 125.0
    assert abs(sum(res["outcome_shares"].values()) - 1.0) < 1e-3


def test_eval_commonroad_file_and_render_and_export(tmp_path, shared_dir):
    xml = shared_dir / "scenarios" / "commonroad" / "DEU_Flensburg-26_1_T-1.xml"
    out = tmp_path / "cr.json"
    assert main(["eval", "--setting", "B125", "--scenario", str(xml), "--json", str(out),
                 "--quiet"]) == 0
    assert json.loads(out.read_text())["episodes_detail"][0]["outcome"] == "success"
    png, sol = tmp_path / "run.png", tmp_path / "sol.xml"
    assert main(["render", "--scenario", "test:0:1", "--setting", "B125", "--out", str(png),
                 "--solution", str(sol)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG" and sol.exists()
    gif = tmp_path / "run.gif"
    assert main(["render", "--scenario", "test:0:2", "--setting", "B125", "--out", str(gif)]) == 0
    assert gif.read_bytes()[:3] == b"GIF"
    exp = tmp_path / "exp"
    assert main(["scenarios", "export", "--suite", "test", "--n", "2", "--seed", "4",
                 "--out", str(exp)]) == 0
    assert sorted(p.name for p in exp.iterdir()) == ["test-4-0000.xml", "test-4-0001.xml"]


def test_bench_env_json(tmp_path):
    out = tmp_path / "env.json"
    assert main(["bench", "env", "--steps", "300", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["steps"] == 300 and res["steps_per_s"] > 0


def test_eval_errors_are_clear():
    run = lambda *a: subprocess.run([sys.executable, "-m", "l2s.cli", *a],  # noqa: E731
                                    capture_output=True, text=True)
    p = run("eval", "--setting", "B9x", "--n", "1")
    assert p.returncode == 2 and "unknown setting" in p.stderr and "Traceback" not in p.stderr
    p = run("eval", "--setting", "B125", "--suite", "nope", "--n", "1")
    assert p.returncode == 2 and "--suite" in p.stderr
    p = run("eval", "--setting", "B125", "--scenario", "/nonexistent.xml")
    assert p.returncode == 2 and "nonexistent" in p.stderr


@pytest.mark.parametrize("argv, message", [
    (["render", "--out", "x.png"], "--scenario is required"),
    (["render", "--scenario", "test:0:1", "--out", "x.png", "--solution", "/nonexistent/s.xml"],
     "--solution: no directory"),
    (["bench", "planner", "--reps", "0"], "--reps must be >= 1"),
    (["train", "--minutes", "1", "--out", "x", "--set", "envs=0"], "--set envs: must be >= 1"),
    (["train", "--minutes", "1", "--out", "x", "--set", 'hidden="x"'], "expected an integer"),
    (["train", "--minutes", "1", "--out", "x", "--set", "gamma=1.5"], "must be in [0, 1]"),
    (["train", "--minutes", "1", "--out", "x", "--set", "nope=1"],
     "--set: unknown setting(s) ['nope']"),
    (["scenarios", "export", "--n", "-1", "--out", "x"], "--n must be in [1, 100000]"),
    (["eval", "--setting", "B125", "--seed", "-1", "--n", "2"], "--seed must be >= 0"),
    (["eval", "--setting", "B125", "--scenario", "test:-1:0"], "must be >= 0"),
])
def test_bad_cli_arguments_are_one_line_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())             # nothing was written before the check


def test_an_unreadable_checkpoint_is_a_checkpoint_error(tmp_path, capsys):
    (tmp_path / "model.pt").write_text("garbage\n")
    assert main(["eval", "--setting", "RL", "--scenario", "test:0:1",
                 "--checkpoint", str(tmp_path)]) == 2
    assert "is unreadable" in capsys.readouterr().err
