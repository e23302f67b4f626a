"""`l2s bench planner`: per-cycle runtime and outcome counts on the fixed scenes.

Timing covers one full `Planner.plan` call (sampling, generation, checks, collision,
cost, selection with exact fcl verification, statistics). `median_ms` runs with the
fallback disabled so it measures the setting's own candidate set (the paper's figure);
`*_with_fallback` is the same cycle with the fallback enabled, which only differs where
the setting finds nothing feasible (the fixed RL goal can be infeasible in a scene).

`busy` > 0 (`l2s bench planner --busy N`): the same cycles are also timed with N other
processes spinning on the machine, in blocks that alternate with idle blocks
(l2s.tools.busy), and each row gets `busy_median_ms`, `busy_p95_ms` and
`busy_over_idle` (busy median / idle median, the two from the same interleaved run).
"""
from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import replace

import numba
import numpy as np

from l2s.core.setting import needs_goal
from l2s.planner.config import PlannerConfig
from l2s.planner.planner import Planner
from l2s.planner.scenes import BENCH_GOAL, SCENES, scene
from l2s.core.results import write_json
from l2s.planner.buffers import threading_layer
from l2s.tools.busy import Busy, load_average, ratio

SETTINGS = ("B800", "B125", "RL", "RL1", "RL2", "RL3", "RLA")
# Frenetix 0.4.0 on a 2-core machine, the reference docs/planner.md compares with ("Measured")
FRENETIX_MS = {"800": [48.0, 113.0], "125": [7.0, 15.0]}


def _time(planner: Planner, problem, setting, goal, reps: int, warmup: int):
    for _ in range(warmup):
        planner.plan(problem, setting, goal)
    times, result = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        result = planner.plan(problem, setting, goal)
        times.append((time.perf_counter() - t0) * 1e3)
    return np.array(times), result


def _interleaved(planner: Planner, problem, setting, goal, reps: int, warmup: int,
                 busy: Busy, blocks: int = 10):
    """Idle and busy times of the same cycle, in alternating blocks of reps/blocks each."""
    for _ in range(warmup):
        planner.plan(problem, setting, goal)
    idle, loaded, result = [], [], None
    per = max(1, reps // blocks)
    for _ in range(blocks):
        for times, on in ((idle, False), (loaded, True)):
            busy.resume() if on else busy.pause()
            t, result = _time(planner, problem, setting, goal, per, 0)
            times.extend(t)
    busy.pause()
    return np.array(idle), np.array(loaded), result


def run(reps: int = 200, warmup: int = 20, scenes=SCENES, settings=SETTINGS,
        progress=None, busy: int = 0) -> dict:
    base = PlannerConfig()
    strict = Planner(replace(base, fallback_setting=""))
    full = Planner(base)
    out: dict = {"scenes": {}, "load_average_before": load_average()}
    with Busy(busy) as spinners:
        _scenes(out, strict, full, scenes, settings, reps, warmup, spinners, progress)
    out["load_average_after"] = load_average()
    if busy:
        out["busy"] = {"processes": busy, "worst_busy_over_idle": max(
            row["busy_over_idle"] for rows in out["scenes"].values() for row in rows.values())}
    _summary(out, base, reps, warmup, busy)
    return out


def _scenes(out, strict, full, scenes, settings, reps, warmup, spinners: Busy, progress):
    for name in scenes:
        problem = scene(name)
        rows = {}
        for setting in settings:
            goal = BENCH_GOAL if needs_goal(setting) else None
            loaded = None
            if spinners.n:
                times, loaded, res = _interleaved(strict, problem, setting, goal, reps, warmup,
                                                  spinners)
            else:
                times, res = _time(strict, problem, setting, goal, reps, warmup)
            times_fb, res_fb = _time(full, problem, setting, goal, reps, warmup)
            rows[setting] = {
                "candidates": res.stats.candidates, **res.stats.counts,
                "median_ms": round(float(np.median(times)), 4),
                "p95_ms": round(float(np.percentile(times, 95)), 4),
                "fallback": res_fb.stats.fallback,
                "median_ms_with_fallback": round(float(np.median(times_fb)), 4),
                "p95_ms_with_fallback": round(float(np.percentile(times_fb, 95)), 4),
                "chosen_goal": res_fb.stats.chosen_goal,
            }
            line = f"{name:10s} {setting:5s} median {rows[setting]['median_ms']:.3f} ms"
            if loaded is not None:
                busy_median = round(float(np.median(loaded)), 4)
                # the ratio of the two medians as reported, so the JSON checks out by hand
                # (from the unrounded ones, 0.6714 / 0.3267 came out 2.05, not 2.06)
                rows[setting].update(
                    busy_median_ms=busy_median,
                    busy_p95_ms=round(float(np.percentile(loaded, 95)), 4),
                    busy_over_idle=ratio(busy_median, rows[setting]["median_ms"]))
                line += (f", busy {rows[setting]['busy_median_ms']:.3f} ms "
                         f"({rows[setting]['busy_over_idle']}x)")
            if progress:
                progress(line)
        out["scenes"][name] = rows


def _summary(out: dict, base: PlannerConfig, reps: int, warmup: int, busy: int) -> None:
    s4 = out["scenes"].get("straight4", {})
    ratios = {}
    if "B800" in s4:
        ratios["frenetix_800_over_l2s_B800"] = [round(v / s4["B800"]["median_ms"], 1)
                                                for v in FRENETIX_MS["800"]]
    if "B125" in s4:
        ratios["frenetix_125_over_l2s_B125"] = [round(v / s4["B125"]["median_ms"], 1)
                                                for v in FRENETIX_MS["125"]]
    if "B800" in s4 and "RL2" in s4:
        ratios["B800_over_RL2"] = round(s4["B800"]["median_ms"] / s4["RL2"]["median_ms"], 2)
    out["ratios"] = ratios
    out["reference"] = {"frenetix_0.4.0_ms_2_cores": FRENETIX_MS,
                        "targets_ms_straight4": {"B800": 3.0, "B125": 0.8, "RL2": 0.8, "RL": 0.25}}
    out["run"] = {"reps": reps, "warmup": warmup, "rl_goal": list(BENCH_GOAL), "busy": busy,
                  "planner_threads": numba.get_num_threads(),
                  "threading_layer": threading_layer(),
                  "python": sys.version.split()[0], "numpy": np.__version__,
                  "platform": platform.platform(), "cpus": os.cpu_count(),
                  "config": base.to_dict()}


def main(json_path: str | None, reps: int, warmup: int, busy: int = 0) -> dict:
    res = run(reps, warmup, progress=lambda m: print(m, file=sys.stderr, flush=True), busy=busy)
    if json_path:
        write_json(json_path, res)
    return res
