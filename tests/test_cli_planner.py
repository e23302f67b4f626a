import json
import subprocess
import sys

from l2s.cli import main


def test_bench_planner_json_shape(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "planner", "--json", str(out), "--reps", "3", "--warmup", "1"]) == 0
    res = json.loads(out.read_text())
    assert set(res["scenes"]) == {"straight4", "curve4", "straight1"}
    row = res["scenes"]["straight4"]["B800"]
    for key in ("candidates", "feasible", "invalid", "kinematic", "boundary", "obstacle",
                "median_ms", "p95_ms"):
        assert key in row
    assert row["candidates"] == 800
    assert sum(row[k] for k in ("feasible", "invalid", "kinematic", "boundary", "obstacle")) == 800
    assert [res["scenes"]["straight4"][s]["candidates"] for s in ("RL", "RL1", "RL2", "RL3")] == \
        [1, 27, 125, 343]
    # the ratio's arithmetic, not a speed: a wall-clock comparison fails on a loaded machine
    b800 = res["scenes"]["straight4"]["B800"]["median_ms"]
    assert res["ratios"]["frenetix_800_over_l2s_B800"] == [round(v / b800, 1)
                                                           for v in res["reference"][
                                                               "frenetix_0.4.0_ms_2_cores"]["800"]]


def test_plan_writes_png(tmp_path):
    png = tmp_path / "plan.png"
    assert main(["plan", "--scene", "curve4", "--setting", "RL2", "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors_are_one_line_not_tracebacks():
    proc = subprocess.run([sys.executable, "-m", "l2s.cli", "plan", "--setting", "B0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "unknown setting" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "l2s.cli", "plan", "--setting", "RL",
                           "--goal", "9,1,1"], capture_output=True, text=True)
    assert proc.returncode == 2 and "goal.d" in proc.stderr


def test_the_cycle_picture_is_cropped_to_the_scene_with_the_legend_off_the_drawing(tmp_path):
    """Before: a 120 m x 8 m road in 1440 x 600 px, ~90 % of the pixels white, the legend
    over the road."""
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image

    from l2s.planner.planner import Planner
    from l2s.planner.scenes import scene
    from l2s.tools.plot import plot_cycle

    png = tmp_path / "b800.png"
    assert main(["plan", "--scene", "straight4", "--setting", "B800", "--png", str(png)]) == 0
    img = np.asarray(Image.open(png).convert("RGB"))
    assert (img.min(-1) > 250).mean() < 0.7
    planner = Planner()
    problem = scene("straight4")
    result = planner.plan(problem, "B800", keep_candidates=True)
    fig, ax = plt.subplots(figsize=(12, 3))
    plot_cycle(problem, result, planner.config.vehicle, "", ax=ax)
    fig.canvas.draw()
    legend, frame = ax.get_legend().get_window_extent(), ax.get_window_extent()
    assert legend.x0 >= frame.x1 or legend.y1 <= frame.y0      # beside or below, never on it
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    x0, x1 = ax.get_xlim()
    assert x1 - x0 < 80                                         # the candidates' reach, not the road's
    plt.close(fig)


def test_bench_planner_busy_reports_idle_and_busy_side_by_side():
    from l2s.tools.bench_planner import run

    res = run(reps=4, warmup=1, scenes=("straight4",), settings=("B125", "RL"), busy=1)
    for row in res["scenes"]["straight4"].values():
        assert row["busy_median_ms"] > 0 and row["median_ms"] > 0
        assert row["busy_over_idle"] == round(row["busy_median_ms"] / row["median_ms"], 2)
    assert res["busy"]["processes"] == 1 and res["run"]["busy"] == 1
    assert res["busy"]["worst_busy_over_idle"] == max(
        r["busy_over_idle"] for r in res["scenes"]["straight4"].values())
    assert len(res["load_average_before"]) == 3 and len(res["load_average_after"]) == 3
