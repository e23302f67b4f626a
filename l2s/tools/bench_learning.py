"""`l2s bench learning`: the whole cost of learning to sample, on real CommonRoad files.

What the agent costs and what it buys, per setting on the same files in one run: per cycle,
the planner's wall time and (RL settings) the world model's inference beside it, summed as
the cycle's compute; the candidates evaluated; CommonRoad's success, plain and strict (no
fallback cycle); and of the trajectories each cycle chose, the planner's analytic cost
(`cost.py`'s weighted sum) and the exact clearance to the obstacles. The uniform settings
(B800, B125) are the reference: `compute_over_B800` is each setting's median compute over
B800's, so "equal compute" reads off one column.

The episodes are `l2s bench peers`'s l2s rows (the `l2s eval` loop and judge, resumable
through `<json>.rows.jsonl`), with no peer. The analytic cost and the clearance are means
over every cycle each setting drove: the runs take different paths, so they compare what
each setting settles for, not cycle-for-cycle choices.
"""
from __future__ import annotations

from l2s.tools import bench_peers

DEFAULT_SETTINGS = ("B800", "B125", "RL", "RL2", "RLA")
REFERENCE = "l2s B800"


def learning_table(table: list[dict]) -> list[dict]:
    """One line per setting: compute, candidates, success, cost and clearance."""
    by = {t["planner"]: t for t in table}
    ref = by.get(REFERENCE, {})
    ref_compute = (ref.get("cycle_with_inference_ms") or ref.get("cycle_ms") or {}).get("median")
    lines = []
    for t in table:
        compute = t.get("cycle_with_inference_ms") or t["cycle_ms"]
        line = {
            "setting": t["planner"].removeprefix("l2s "),
            "files": t["files"], "driven": t["driven"],
            "success": t["cr_success"], "success_rate": t["cr_success_rate_driven"],
            "success_no_fallback": t.get("cr_success_no_fallback"),
            "success_rate_no_fallback": (round(t["cr_success_no_fallback"] / t["driven"], 4)
                                         if t.get("driven") else None),
            "fallback_cycle_rate": t.get("fallback_cycle_rate"),
            "cycles": t["cycles"],
            "candidates_per_cycle_mean": (t.get("candidates_per_cycle") or {}).get("mean"),
            "planner_ms": t["cycle_ms"],
            "inference_ms": t.get("inference_ms"),
            "compute_ms": compute,
            "compute_over_B800": (round(compute["median"] / ref_compute, 3)
                                  if compute.get("median") and ref_compute else None),
            "chosen_cost_mean": (t.get("chosen_cost") or {}).get("mean"),
            "clearance_m_mean": (t.get("clearance_m") or {}).get("mean"),
            "clearance_m_median": (t.get("clearance_m") or {}).get("median"),
        }
        lines.append(line)
    return lines


def format_table(lines: list[dict]) -> str:
    head = ("setting", "driven", "success", "strict", "fallback cycles", "candidates/cycle",
            "planner ms", "inference ms", "compute ms", "x B800", "cost", "clearance m")
    out = [" | ".join(head)]
    for t in lines:
        inf = (t["inference_ms"] or {}).get("median")
        out.append(" | ".join(str(v) for v in (
            t["setting"], t["driven"], t["success"], t["success_no_fallback"],
            t["fallback_cycle_rate"], t["candidates_per_cycle_mean"],
            t["planner_ms"]["median"], "-" if inf is None else inf, t["compute_ms"]["median"],
            t["compute_over_B800"], t["chosen_cost_mean"], t["clearance_m_mean"])))
    return "\n".join(out)


def main(spec: str, json_path: str | None, settings: str | None, limit: int | None,
         planning_problem: int | None, replan_steps: int, checkpoint: str | None) -> dict:
    """`bench peers` with no peer (its checks of the arguments, its resumable rows), then
    the learning table beside its own."""
    from l2s.core.results import write_json

    res = bench_peers.main(spec, json_path, ",".join(DEFAULT_SETTINGS) if settings is None
                           else settings, None, limit, planning_problem, replan_steps,
                           checkpoint)
    res["learning"] = learning_table(res["table"])
    if json_path:
        write_json(json_path, res)
    return res
