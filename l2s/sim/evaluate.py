"""`l2s eval`: closed-loop episodes in-process and the paper's metrics.

Results are resumable: every finished episode is appended to `<json>.episodes.jsonl` with the
run's key (setting, suite/seed or file, config hash); a rerun with the same key skips what is
there. The final JSON is written when all episodes are done.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import time
from dataclasses import asdict
from typing import Callable, Iterable, Protocol

import numpy as np
from tqdm import tqdm

from l2s.planner.planner import Planner
from l2s.sim.episode import OUTCOMES, Episode, EpisodeConfig
from l2s.sim.scenario import Scenario
from l2s.core.results import write_json

CLASSES = ("feasible", "invalid", "kinematic", "boundary", "obstacle")


class GoalProposer(Protocol):
    """What RL settings need: a fresh recurrent state per episode, one goal per cycle."""

    def reset(self) -> None: ...

    def __call__(self, observation: dict, reward: float, is_first: bool) -> np.ndarray: ...


def run_episode(scenario: Scenario, config: EpisodeConfig, planner: Planner,
                proposer: GoalProposer | None = None) -> Episode:
    ep = Episode(scenario, config, planner)
    needs_goal = config.setting.startswith("RL")
    if needs_goal and proposer is None:
        raise ValueError(f"setting {config.setting} needs a goal proposer (a checkpoint)")
    if proposer is not None:
        proposer.reset()
    first, reward = True, 0.0
    while not ep.done:
        goal = proposer(ep.observation(), reward, first) if needs_goal else None
        reward, _, _, _ = ep.run_cycle(goal)
        first = False
    return ep


def config_key(setting: str, source: str, config: EpisodeConfig, extra: str = "") -> str:
    blob = json.dumps({"setting": setting, "source": source, "config": asdict(config),
                       "extra": extra}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def evaluate(scenarios: Iterable[Callable[[], Scenario]] | list[Scenario], config: EpisodeConfig,
             source: str, json_path: str | None = None, proposer: GoalProposer | None = None,
             proposer_id: str = "", progress: bool = True, total: int | None = None) -> dict:
    """Run every scenario (objects or zero-argument factories) and aggregate."""
    planner = Planner(config.planner)
    key = config_key(config.setting, source, config, proposer_id)
    done: dict[str, dict] = {}
    jsonl = f"{json_path}.episodes.jsonl" if json_path else None
    if jsonl and os.path.exists(jsonl):
        with open(jsonl) as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue      # a line cut by an interrupted run
                if row.get("key") == key:
                    done[row["scenario_key"]] = row["summary"]
    items = list(scenarios)
    details: list[dict] = []
    t0 = time.time()
    bar = tqdm(total=total or len(items), desc=f"eval {config.setting}", file=sys.stderr,
               disable=not progress, unit="ep")
    out = open(jsonl, "a") if jsonl else None
    try:
        for k, item in enumerate(items):
            skey = str(k)
            if skey in done:
                details.append(done[skey])
                bar.update(1)
                continue
            scenario = item() if callable(item) else item
            planner.reseed(config.planner.seed + k)
            ep = run_episode(scenario, config, planner, proposer)
            summary = ep.summary()
            details.append(summary)
            if out:
                out.write(json.dumps({"key": key, "scenario_key": skey, "summary": summary}) + "\n")
                out.flush()
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([d['outcome'] == 'success' for d in details]):.3f}")
    finally:
        bar.close()
        if out:
            out.close()
    result = aggregate(config.setting, details)
    result["run"] = {"source": source, "key": key, "wall_s": round(time.time() - t0, 2),
                     "config": asdict(config), "proposer": proposer_id,
                     "python": sys.version.split()[0], "platform": platform.platform()}
    if json_path:
        write_json(json_path, result)
    return result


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
    return {"scenario": scenario, "setting": setting, "outcome": "error", "reason": reason,
            "cycles": 0, "time": 0.0, "speed_at_s": {"3": None, "5": None, "7": None},
            "min_obstacle_distance_m": None, "candidates": 0,
            "counts": {k: 0 for k in CLASSES}, "fallback_cycles": 0, "runtime_ms": []}


def aggregate(setting: str, details: list[dict]) -> dict:
    n = len(details)
    rate = {o: (sum(d["outcome"] == o for d in details) / n if n else 0.0)
            for o in OUTCOMES + ("error",)}
    cycles = sum(d["cycles"] for d in details)
    cand = sum(d["candidates"] for d in details)
    counts = {c: sum(d["counts"][c] for d in details) for c in CLASSES}
    runtimes = [r for d in details for r in d["runtime_ms"]]
    return {
        "setting": setting, "episodes": n,
        "success_rate": rate["success"], "collision_rate": rate["collision"],
        "boundary_rate": rate["boundary"], "timelimit_rate": rate["timelimit"],
        "planner_failure_rate": rate["planner_failure"],
        "error_rate": rate["error"],
        "samples_per_cycle": round(cand / cycles, 3) if cycles else 0.0,
        "feasible_share": round(counts["feasible"] / cand, 4) if cand else 0.0,
        "outcome_shares": {c: round(counts[c] / cand, 4) if cand else 0.0 for c in CLASSES},
        "fallback_cycle_rate": round(sum(d["fallback_cycles"] for d in details) / cycles, 5)
        if cycles else 0.0,
        "episodes_with_fallback_rate": (sum(d["fallback_cycles"] > 0 for d in details) / n
                                        if n else 0.0),
        "min_obstacle_distance_m": _stats([d["min_obstacle_distance_m"] for d in details],
                                          ("mean", "median", "p5")),
        "runtime_ms": _stats(runtimes),
        "cycles": cycles,
        "episodes_detail": [{k: v for k, v in d.items() if k != "runtime_ms"} for d in details],
    }
