"""The suite table: episode summaries in, the paper's rates and shares out.

Plain arithmetic over summary dicts (`Episode.summary`), so the gateway builds its tables
with the same code as `l2s eval` without importing the planner or the simulator.
"""
from __future__ import annotations

import numpy as np

from l2s.core.outcomes import CANDIDATE_CLASSES, EPISODE_OUTCOMES, ERROR


def _stats(values, keys=("mean", "median", "p95")) -> dict:
    v = np.asarray([x for x in values if x is not None], float)
    if v.size == 0:
        return {k: None for k in keys}
    fn = {"mean": np.mean, "median": np.median, "p95": lambda a: np.percentile(a, 95),
          "p5": lambda a: np.percentile(a, 5)}
    return {k: round(float(fn[k](v)), 4) for k in keys}


def error_summary(scenario: str, setting: str, reason: str) -> dict:
    """The episode summary of a run that never drove (bad scenario, lost, crashed): it counts
    as an `error` episode in every table."""
    return {"scenario": scenario, "setting": setting, "outcome": ERROR, "reason": reason,
            "cycles": 0, "time": 0.0, "speed_at_s": {"3": None, "5": None, "7": None},
            "min_obstacle_distance_m": None, "candidates": 0,
            "counts": {k: 0 for k in CANDIDATE_CLASSES}, "fallback_cycles": 0, "held_cycles": 0,
            "runtime_ms": []}


REFUSED = "refused"     # a CommonRoad file l2s did not drive (the reason names the feature)


def aggregate(setting: str, details: list[dict]) -> dict:
    """One row of the table: a rate per outcome (`<outcome>_rate`), the paper's strict
    success (`success_rate_no_fallback`: success with no uniform-fallback cycle), candidate
    shares per class, fallback rates, clearance and runtime statistics, CommonRoad's verdict
    where the episodes were CommonRoad files, and the episodes themselves. Refused files are
    listed and counted apart; they are no episodes."""
    refused = [d for d in details if d["outcome"] == REFUSED]
    details = [d for d in details if d["outcome"] != REFUSED]
    n = len(details)
    outcomes = EPISODE_OUTCOMES + (ERROR,)
    rate = {o: (sum(d["outcome"] == o for d in details) / n if n else 0.0) for o in outcomes}
    cycles = sum(d["cycles"] for d in details)
    cand = sum(d["candidates"] for d in details)
    counts = {c: sum(d["counts"][c] for d in details) for c in CANDIDATE_CLASSES}
    runtimes = [r for d in details for r in d["runtime_ms"]]
    return {
        "setting": setting, "episodes": n,
        **{f"{o}_rate": rate[o] for o in outcomes},
        "success_rate_no_fallback": (sum(d["outcome"] == "success" and d["fallback_cycles"] == 0
                                         for d in details) / n if n else 0.0),
        "samples_per_cycle": round(cand / cycles, 3) if cycles else 0.0,
        "feasible_share": round(counts["feasible"] / cand, 4) if cand else 0.0,
        "outcome_shares": {c: round(counts[c] / cand, 4) if cand else 0.0
                           for c in CANDIDATE_CLASSES},
        "fallback_cycle_rate": round(sum(d["fallback_cycles"] for d in details) / cycles, 5)
        if cycles else 0.0,
        "episodes_with_fallback_rate": (sum(d["fallback_cycles"] > 0 for d in details) / n
                                        if n else 0.0),
        # of all cycles, those that held the last plan (CommonRoad runs; in the fallback rate)
        "held_cycle_rate": round(sum(d.get("held_cycles", 0) for d in details) / cycles, 5)
        if cycles else 0.0,
        "min_obstacle_distance_m": _stats([d["min_obstacle_distance_m"] for d in details],
                                          ("mean", "median", "p5")),
        "runtime_ms": _stats(runtimes),
        "cycles": cycles,
        **({"commonroad": commonroad_table(details, refused)}
           if refused or any("cr_goal_reached" in d for d in details) else {}),
        "episodes_detail": [{k: v for k, v in d.items() if k != "runtime_ms"}
                            for d in details + refused],
    }


def cr_success(d: dict) -> bool:
    """CommonRoad's success: its goal test reached, no collision, no road-boundary collision."""
    return bool(d.get("cr_goal_reached")) and not d.get("cr_collision") and not d.get("cr_offroad")


def commonroad_table(details: list[dict], refused: list[dict]) -> dict:
    """A folder of CommonRoad files: what imported, CommonRoad's verdict on what drove, and
    whether l2s's own outcome agrees with it."""
    judged = [d for d in details if "cr_goal_reached" in d]
    n = len(judged)
    reasons: dict[str, int] = {}
    for d in refused:
        key = d.get("refusal", d.get("reason", ""))
        reasons[key] = reasons.get(key, 0) + 1
    ok = [d for d in judged if cr_success(d)]
    solutions = [d for d in ok if d.get("cr_solution_valid") is not None]
    return {
        "files": n + len(refused), "imported": n, "refused": len(refused),
        "import_rate": round(n / (n + len(refused)), 4) if n + len(refused) else 0.0,
        "refused_by_reason": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "cr_success_rate": round(len(ok) / n, 4) if n else 0.0,
        "cr_success_rate_no_fallback": (round(sum(d["fallback_cycles"] == 0 for d in ok) / n, 4)
                                        if n else 0.0),
        "cr_collisions": sum(bool(d.get("cr_collision")) for d in judged),
        "cr_offroad": sum(bool(d.get("cr_offroad")) for d in judged),
        "timelimits": sum(d["outcome"] == "timelimit" for d in judged),
        "planner_failures": sum(d["outcome"] == "planner_failure" for d in judged),
        "solutions_checked": len(solutions),
        "solutions_valid": sum(bool(d["cr_solution_valid"]) for d in solutions),
        "verdict_agrees": sum((d["outcome"] == "success") == cr_success(d) for d in judged),
    }
