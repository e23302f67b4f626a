"""CommonRoad import over folders of files: how many import, why the rest are refused, time.

`python -m l2s.tools.bench_import --json OUT.json DIR_OR_FILE...` imports every planning
problem of every .xml file and writes per-problem rows (file, planning problem, ok, reason,
build milliseconds, goal kind, target goal state, route, lane changes, target s-interval and
the ego's s on Gamma, Gamma's largest curvature, the share of the target CommonRoad's goal
test accepts) and the totals: imported / refused per reason, median and largest time to read
a file (commonroad-io), to build a problem (l2s) and both.
"""
from __future__ import annotations

import argparse
import glob
import os
import re
import sys
import time
from collections import Counter

import numpy as np

from l2s.core.results import write_json
from l2s.sim.commonroad_io import read_commonroad_bytes, scenario_of
from l2s.sim.scenario import ScenarioError


def files_of(paths: list[str]) -> list[str]:
    out = []
    for p in paths:
        out += sorted(glob.glob(os.path.join(p, "*.xml"))) if os.path.isdir(p) else [p]
    return out


def reason_key(message: str) -> str:
    """The refusal reason without the file, ids and numbers (to count reasons)."""
    text = message.split(": ", 1)[-1]
    text = re.sub(r"planning problem \d+: ", "", text)
    text = re.sub(r"\[[^\]]*\]|-?\d+(\.\d+)?", "#", text)
    return text[:120]


def target_in_goal(sc, n: int = 21) -> float:
    """Share of points of the target stretch on Gamma (d = 0, Gamma's heading, the goal
    velocity's middle, the window's middle) that CommonRoad's GoalRegion.is_reached
    accepts: where it is low, driving along Gamma cannot meet the goal (e.g. orientation)."""
    from commonroad.scenario.state import KSState

    g, src = sc.goal, sc.commonroad
    gs = src.problem.goal.state_list[sc.meta["goal_state"]]
    v = (0.5 * (gs.velocity.start + gs.velocity.end) if gs.has_value("velocity") else 0.0)
    t = src.initial_time_step + int(round(0.5 * (g.t_lo + g.t_hi) / sc.dt))
    s = np.linspace(g.s_lo, g.s_hi, n)
    x, y = sc.path.to_cartesian(s, np.zeros_like(s))
    psi = sc.path.heading_at(s)
    ok = [src.problem.goal.is_reached(KSState(time_step=t, position=np.array([x[i], y[i]]),
                                              velocity=float(v), orientation=float(psi[i]),
                                              steering_angle=0.0)) for i in range(n)]
    return round(float(np.mean(ok)), 3)


def row_of(cr, pps, name: str, pid: int) -> dict:
    t = time.perf_counter()
    row = {"file": name, "planning_problem": pid}
    try:
        sc = scenario_of(cr, pps, pid, name)
    except ScenarioError as exc:
        row.update(ok=False, reason=str(exc))
    else:
        s_ego = float(sc.path.to_curvilinear(np.array([sc.ego.x]), np.array([sc.ego.y]))[0][0])
        row.update(ok=True, reason="", goal_kind=sc.meta["goal_kind"],
                   goal_state=sc.meta["goal_state"], route=sc.meta["route"],
                   lane_changes=sc.meta["lane_changes"],
                   goal_s=[round(sc.goal.s_lo, 2), round(sc.goal.s_hi, 2)],
                   ego_s=round(s_ego, 2), time_limit=sc.time_limit,
                   max_kappa=round(float(np.abs(sc.path.kappa).max()), 4),
                   target_in_goal=target_in_goal(sc))
    row["build_ms"] = round((time.perf_counter() - t) * 1e3, 1)
    return row


def run(paths: list[str]) -> dict:
    """Every planning problem of every file; the first build pays numba's and the route
    planner's start-up, so a warm-up file is imported once before timing."""
    rows = []
    read_ms, file_ms = [], []
    for k, path in enumerate(files_of(paths)):
        name = os.path.basename(path)
        with open(path, "rb") as fh:
            data = fh.read()
        t = time.perf_counter()
        try:
            cr, pps = read_commonroad_bytes(data, name)
        except ScenarioError as exc:
            rows.append({"file": name, "planning_problem": None, "ok": False,
                         "reason": str(exc), "build_ms": 0.0})
            continue
        read_ms.append((time.perf_counter() - t) * 1e3)
        pids = sorted(int(k) for k in pps.planning_problem_dict)
        if k == 0 and pids:
            try:
                scenario_of(cr, pps, pids[0], name)      # warm-up, not timed
            except ScenarioError:
                pass
        new = [row_of(cr, pps, name, pid) for pid in pids] or [
            {"file": name, "planning_problem": None, "ok": False,
             "reason": f"{name}: no planning problem", "build_ms": 0.0}]
        rows += new
        file_ms.append(read_ms[-1] + sum(r["build_ms"] for r in new))
    ok = sum(r["ok"] for r in rows)
    refused = Counter(reason_key(r["reason"]) for r in rows if not r["ok"])
    build = [r["build_ms"] for r in rows if r["ok"]]

    def stats(v):
        return ({"median": round(float(np.median(v)), 1), "max": round(float(np.max(v)), 1)}
                if v else None)

    return {"files": len(files_of(paths)), "planning_problems": len(rows), "imported": ok,
            "imported_rate": round(ok / max(len(rows), 1), 4), "refused": dict(refused),
            "ms_read_per_file": stats(read_ms), "ms_build_per_problem": stats(build),
            "ms_per_file": stats(file_ms),
            "lane_change_routes": sum(1 for r in rows if r.get("lane_changes")),
            "goal_kinds": dict(Counter(r.get("goal_kind") for r in rows if r["ok"])),
            "target_in_goal_zero": sum(1 for r in rows if r["ok"] and r["target_in_goal"] == 0),
            "target_in_goal_median": (round(float(np.median([r["target_in_goal"] for r in rows
                                                             if r["ok"]])), 3)
                                      if ok else None),
            "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="folders of .xml files, or files")
    ap.add_argument("--json", required=True, help="where to write the result")
    args = ap.parse_args(argv)
    res = run(args.paths)
    write_json(args.json, res)
    brief = {k: v for k, v in res.items() if k != "rows"}
    print(brief)
    return 0


if __name__ == "__main__":
    sys.exit(main())
