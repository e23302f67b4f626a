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

from l2s.core.setting import needs_goal
from l2s.planner.planner import Planner
from l2s.sim.commonroad_verdict import commonroad_fields
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.metrics import REFUSED, aggregate
from l2s.sim.scenario import Scenario, ScenarioError
from l2s.core.results import read_jsonl, write_json

class GoalProposer(Protocol):
    """What RL settings need: a fresh recurrent state per episode, one goal per cycle."""

    def reset(self) -> None: ...

    def __call__(self, observation: dict, reward: float, is_first: bool) -> np.ndarray: ...


def run_episode(scenario: Scenario, config: EpisodeConfig, planner: Planner,
                proposer: GoalProposer | None = None,
                rng: np.random.Generator | None = None) -> Episode:
    """Drive one scenario to its end; `rng`: the run's generator (the `random` setting)."""
    ep = Episode(scenario, config, planner, rng)
    wants_goal = needs_goal(config.setting)
    if wants_goal and proposer is None:
        raise ValueError(f"setting {config.setting} needs a goal proposer (a checkpoint)")
    if proposer is not None:
        proposer.reset()
    first, reward = True, 0.0
    while not ep.done:
        goal = proposer(ep.observation(), reward, first) if wants_goal else None
        reward, _, _, _ = ep.run_cycle(goal)
        first = False
    return ep


def suite_rng(config: EpisodeConfig, index: int) -> np.random.Generator:
    """The `random` setting's generator for scenario `index` of an evaluation: seeded with
    PlannerConfig.seed + index, so any episode reproduces alone (the simulator service
    sends the planner the same seed)."""
    return np.random.default_rng(config.planner.seed + index)


def config_key(setting: str, source: str, config: EpisodeConfig, extra: str = "") -> str:
    blob = json.dumps({"setting": setting, "source": source, "config": asdict(config),
                       "extra": extra}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def refused_row(name: str, setting: str, exc: ScenarioError) -> dict:
    """The row of a CommonRoad file l2s did not drive: the file and CommonRoad's feature."""
    reason = str(exc)
    refusal = reason.split(": ", 1)[1] if reason.startswith(f"{name}: ") else reason
    return {"scenario": name, "file": name, "setting": setting, "outcome": REFUSED,
            "reason": reason, "refusal": refusal.split(" (")[0][:120]}


def _loadavg() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages (None where the platform has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def evaluate(scenarios: Iterable[Callable[[], Scenario]] | list[Scenario], config: EpisodeConfig,
             source: str, json_path: str | None = None, proposer: GoalProposer | None = None,
             proposer_id: str = "", progress: bool = True, total: int | None = None,
             keys: list[str] | None = None, solutions_dir: str | None = None) -> dict:
    """Run every scenario (objects or zero-argument factories) and aggregate.

    `keys` name the scenarios for resuming (default: their index); a factory that raises
    ScenarioError (a CommonRoad file l2s refuses) gives a `refused` row with the reason.
    CommonRoad files get CommonRoad's verdict in their row (`commonroad_fields`)."""
    planner = Planner(config.planner)
    key = config_key(config.setting, source, config, proposer_id)
    done: dict[str, dict] = {}
    jsonl = f"{json_path}.episodes.jsonl" if json_path else None
    for row in read_jsonl(jsonl):
        if row.get("key") == key:
            done[row["scenario_key"]] = row["summary"]
    items = list(scenarios)
    details: list[dict] = []
    planner_configs: dict[str, dict] = {}     # what the episodes really planned with
    t0 = time.time()
    load_start = _loadavg()
    bar = tqdm(total=total or len(items), desc=f"eval {config.setting}", file=sys.stderr,
               disable=not progress, unit="ep")
    if jsonl:     # the episode log sits beside the JSON, whose folder may not exist yet
        os.makedirs(os.path.dirname(os.path.abspath(jsonl)), exist_ok=True)
    out = open(jsonl, "a") if jsonl else None
    try:
        for k, item in enumerate(items):
            skey = keys[k] if keys else str(k)
            if skey in done:
                details.append(done[skey])
                bar.update(1)
                continue
            try:
                scenario = item() if callable(item) else item
            except ScenarioError as exc:
                scenario = None
                summary = refused_row(skey, config.setting, exc)
            if scenario is not None:
                ep = run_episode(scenario, config, planner, proposer, suite_rng(config, k))
                used = ep.planner.config.to_dict()    # CommonRoad runs: the KS planning config
                planner_configs[json.dumps(used, sort_keys=True)] = used
                summary = ep.summary()
                if ep.judge is not None:
                    summary.update(commonroad_fields(ep, solutions_dir))
            details.append(summary)
            if out:
                out.write(json.dumps({"key": key, "scenario_key": skey, "summary": summary}) + "\n")
                out.flush()
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([d['outcome'] == 'success' for d in details]):.3f}",
                            file=skey[-24:])
    finally:
        bar.close()
        if out:
            out.close()
    result = aggregate(config.setting, details)
    result["run"] = {"source": source, "key": key, "wall_s": round(time.time() - t0, 2),
                     "config": asdict(config), "proposer": proposer_id,
                     "planner_configs": list(planner_configs.values()),
                     "python": sys.version.split()[0], "platform": platform.platform(),
                     # the per-cycle runtimes are only an idle figure where these are low
                     "cpus": os.cpu_count(), "loadavg_start": load_start,
                     "loadavg_end": _loadavg()}
    if json_path:
        write_json(json_path, result)
    return result
