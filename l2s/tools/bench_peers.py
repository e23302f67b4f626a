"""`l2s bench peers`: l2s and a peer planner on the same CommonRoad files, in one run, judged
by the same CommonRoad verdict, with per-cycle planning time.

For every file (sorted by name): l2s in each setting through the path `l2s eval` uses
(`run_episode` + `commonroad_fields`: the KS model executes, CommonRoad's judge ends the run;
RL settings ask the proposer every cycle, checkpoints/real's unless a checkpoint is named),
then the peer (`l2s.tools.peers`, e.g. the CommonRoad reactive planner) on the same planning
problem with the same judge. Rows are appended to `<json>.rows.jsonl` as they finish, keyed
by planner, file content, planning problem and configuration, so an interrupted run resumes
where it stopped; the JSON (rows, a per-planner table, time ratios, machine and configs) is
written at the end.

Per-cycle time: l2s's `Planner.plan` wall time per cycle (`runtime_ms` of the episode's
cycles), and for RL settings the proposer's inference time per cycle beside it (and summed:
`cycle_with_inference_ms`); the peer's `set_desired_velocity` + `plan()` wall time. Files a
planner cannot take (l2s refuses the import, the peer cannot build its reference path) are
`refused` rows, counted apart and as no success.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import time

import numpy as np

from l2s.core.results import read_jsonl, write_json

DEFAULT_SETTINGS = ("B800", "RL2", "RLA")


class _TimedProposer:
    """The goal proposer with each call's wall time kept (world-model inference per cycle)."""

    def __init__(self, proposer):
        self.proposer = proposer
        self.checkpoint_id = getattr(proposer, "checkpoint_id", "")
        self.ms: list[float] = []

    def reset(self) -> None:
        self.proposer.reset()
        self.ms = []

    def __call__(self, observation, reward, is_first):
        t0 = time.perf_counter()
        goal = self.proposer(observation, reward, is_first)
        self.ms.append((time.perf_counter() - t0) * 1e3)
        return goal


def scenario_files(spec: str, limit: int | None = None) -> list[str]:
    """The CommonRoad files of --scenario (a FILE.xml or a folder of them, sorted by name)."""
    if os.path.isdir(spec):
        files = sorted(os.path.join(spec, f) for f in os.listdir(spec) if f.endswith(".xml"))
        if not files:
            raise ValueError(f"--scenario: no CommonRoad .xml file in {spec}")
    elif spec.endswith(".xml"):
        if not os.path.isfile(spec):
            raise ValueError(f"--scenario: no file {spec}")
        files = [spec]
    else:
        raise ValueError(f"--scenario: expected a CommonRoad FILE.xml or a folder of them, "
                         f"got {spec!r}")
    if limit is not None:
        if limit < 1:
            raise ValueError(f"--limit must be >= 1, got {limit}")
        files = files[:limit]
    return files


def parse_settings(text: str) -> list[str]:
    from l2s.core.setting import parse_setting

    names = [s.strip() for s in (text or "").split(",") if s.strip()]
    if not names:
        raise ValueError("--settings: give at least one l2s setting, e.g. B800,RL2,RLA")
    for name in names:
        try:
            parse_setting(name)
        except ValueError as exc:
            raise ValueError(f"--settings: {exc}") from None
    if len(set(names)) != len(names):
        raise ValueError(f"--settings: a setting is named twice in {text!r}")
    return names


def _digest(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()[:12]


def _key(**parts) -> str:
    blob = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _stats(values) -> dict:
    v = np.asarray(values, float)
    if v.size == 0:
        return {"median": None, "p95": None, "mean": None}
    return {"median": round(float(np.median(v)), 4),
            "p95": round(float(np.percentile(v, 95)), 4), "mean": round(float(v.mean()), 4)}


# ------------------------------------------------------------------------------ l2s
def l2s_row(path: str, config, planning_problem, proposer) -> dict:
    """One l2s episode on one file with `config` (an EpisodeConfig), as `l2s eval` drives
    and judges it."""
    from l2s.planner.planner import Planner
    from l2s.sim.commonroad_io import load_commonroad
    from l2s.sim.commonroad_verdict import commonroad_fields
    from l2s.sim.evaluate import refused_row, run_episode, suite_rng
    from l2s.sim.scenario import ScenarioError

    name = os.path.basename(path)
    setting = config.setting
    try:
        scenario = load_commonroad(path, planning_problem=planning_problem)
    except ScenarioError as exc:
        return {**refused_row(name, setting, exc), "planner": f"l2s {setting}"}
    ep = run_episode(scenario, config, Planner(config.planner), proposer, suite_rng(config, 0))
    row = ep.summary()
    row.update(commonroad_fields(ep))
    row["planner"] = f"l2s {setting}"
    row["file"] = name
    if proposer is not None:
        row["inference_ms"] = [round(t, 4) for t in proposer.ms]
    # what each cycle chose: its analytic cost and its exact clearance to the obstacles
    row["chosen_cost"] = [round(float(c["chosen_cost"]["total"]), 4) for c in ep.cycles]
    row["clearance_m"] = [round(float(c["min_obstacle_distance"]), 4) for c in ep.cycles
                          if c.get("min_obstacle_distance") is not None]
    row["candidates_per_cycle"] = [int(c["candidates"]) + int(c.get("fallback_candidates", 0))
                                   for c in ep.cycles]
    return row


def warm_up(settings, proposers) -> None:
    """One untimed planning cycle per setting on a fixed scene: numba's kernels load before
    the first file's first timed cycle."""
    from l2s.planner.planner import Planner
    from l2s.planner.scenes import BENCH_GOAL, scene

    planner = Planner()
    for setting in settings:
        goal = BENCH_GOAL if proposers.get(setting) is not None else None
        planner.plan(scene("straight4"), setting, goal)


# ---------------------------------------------------------------------------- table
def _is_cr_success(row: dict) -> bool:
    from l2s.sim.metrics import cr_success

    return row.get("outcome") != "refused" and cr_success(row)


def summarize(planner: str, rows: list[dict]) -> dict:
    """One planner's line of the peer table."""
    driven = [r for r in rows if r["outcome"] != "refused"]
    ok = [r for r in driven if _is_cr_success(r)]
    runtimes = [t for r in driven for t in r.get("runtime_ms", [])]
    out = {
        "planner": planner, "files": len(rows), "driven": len(driven),
        "refused": len(rows) - len(driven),
        "cr_success": len(ok),
        "cr_success_rate": round(len(ok) / len(rows), 4) if rows else 0.0,
        "cr_success_rate_driven": round(len(ok) / len(driven), 4) if driven else 0.0,
        "cr_collisions": sum(bool(r.get("cr_collision")) for r in driven),
        "cr_offroad": sum(bool(r.get("cr_offroad")) for r in driven),
        "timelimits": sum(r["outcome"] == "timelimit" for r in driven),
        "planner_failures": sum(r["outcome"] == "planner_failure" for r in driven),
        "left_domain": sum(r["outcome"] == "boundary" and not r.get("cr_offroad")
                           for r in driven),
        "solutions_checked": sum(r.get("cr_solution_valid") is not None for r in ok),
        "solutions_valid": sum(bool(r.get("cr_solution_valid")) for r in ok),
        "cycles": len(runtimes),
        "cycle_ms": _stats(runtimes),
    }
    if any("fallback_cycles" in r for r in driven):      # l2s: the paper's strict success
        strict = [r for r in ok if r.get("fallback_cycles", 0) == 0]
        out["cr_success_no_fallback"] = len(strict)
        out["cr_success_rate_no_fallback"] = round(len(strict) / len(rows), 4) if rows else 0.0
        cycles = sum(r.get("cycles", 0) for r in driven)
        out["fallback_cycle_rate"] = (round(sum(r.get("fallback_cycles", 0) for r in driven)
                                            / cycles, 5) if cycles else 0.0)
    inference = [t for r in driven for t in r.get("inference_ms", [])]
    if inference:
        out["inference_ms"] = _stats(inference)
        both = [a + b for r in driven
                for a, b in zip(r.get("runtime_ms", []), r.get("inference_ms", []))]
        out["cycle_with_inference_ms"] = _stats(both)
    for field in ("chosen_cost", "clearance_m", "candidates_per_cycle"):
        values = [v for r in driven for v in r.get(field, [])]
        if values:
            out[field] = _stats(values)
    setup = [r["setup_ms"] for r in driven if r.get("setup_ms") is not None]
    if setup:
        out["setup_ms"] = _stats(setup)
    return out


def ratios(table: list[dict], peer: str) -> dict:
    """Peer per-cycle time over each l2s setting's (median and p95; with inference for RL)."""
    by = {t["planner"]: t for t in table}
    p = by.get(peer, {}).get("cycle_ms", {})
    out = {}
    for name, t in by.items():
        if name == peer:
            continue
        for stat in ("median", "p95"):
            a, b = p.get(stat), t["cycle_ms"].get(stat)
            if a and b:
                out[f"{peer}_over_{name.replace(' ', '_')}_{stat}"] = round(a / b, 1)
        if "cycle_with_inference_ms" in t and p.get("median"):
            m = t["cycle_with_inference_ms"]["median"]
            if m:
                out[f"{peer}_over_{name.replace(' ', '_')}_with_inference_median"] = round(
                    p["median"] / m, 1)
    return out


def brief(row: dict) -> dict:
    """A per-file row of the table (the JSONL keeps every cycle's time)."""
    rt = row.get("runtime_ms", [])
    keep = ("file", "planner", "planning_problem", "outcome", "reason", "refusal", "cycles",
            "time", "cr_goal_reached", "cr_goal_step", "cr_collision", "cr_offroad",
            "cr_solution_valid", "cr_solution_reason", "fallback_cycles", "setup_ms")
    out = {k: row[k] for k in keep if k in row}
    out["cr_success"] = _is_cr_success(row)
    out["cycle_ms_median"] = round(float(np.median(rt)), 4) if rt else None
    if row.get("inference_ms"):
        out["inference_ms_median"] = round(float(np.median(row["inference_ms"])), 4)
    return out


def format_table(table: list[dict]) -> str:
    head = ("planner", "files", "driven", "CR success", "strict", "coll", "offroad",
            "timelimit", "fail", "cycles", "ms/cycle median", "p95")
    lines = [" | ".join(head)]
    for t in table:
        lines.append(" | ".join(str(v) for v in (
            t["planner"], t["files"], t["driven"], t["cr_success"],
            t.get("cr_success_no_fallback", "-"), t["cr_collisions"], t["cr_offroad"],
            t["timelimits"], t["planner_failures"], t["cycles"], t["cycle_ms"]["median"],
            t["cycle_ms"]["p95"])))
    return "\n".join(lines)


# ------------------------------------------------------------------------------ run
def run(files: list[str], settings: list[str], peer_name: str | None = "reactive",
        json_path: str | None = None, planning_problem: int | None = None,
        replan_steps: int = 1, checkpoint: str | None = None, progress=None) -> dict:
    """Every file: each l2s setting, then the peer (None: l2s alone, `l2s bench learning`).
    Resumable through `<json>.rows.jsonl`."""
    from l2s.core.setting import needs_goal
    from l2s.sim.episode import EpisodeConfig

    peer = None
    if peer_name is not None:
        from l2s.tools.peers import load_peer

        peer = load_peer(peer_name)       # first: a missing extra fails before any work
    say = progress or (lambda msg: None)
    from l2s.world_model.checkpoints import agent_domain_for, checkpoint_for

    checkpoint = checkpoint_for("commonroad", checkpoint)   # CommonRoad files: real's agent
    proposers = {}
    for setting in settings:
        if needs_goal(setting):
            if not proposers:
                from l2s.world_model.inference import load_proposer

                shared = _TimedProposer(load_proposer(checkpoint))
            proposers[setting] = shared
    from l2s.planner.buffers import set_planner_threads

    threads = set_planner_threads()       # after torch is loaded (see l2s.cli.planner_threads)
    peer_version = peer.version() if peer is not None else None
    config_dicts = {s: EpisodeConfig(setting=s, replan_steps=replan_steps,
                                     agent_domain=agent_domain_for(s, checkpoint)).validate()
                    for s in settings}
    jsonl = f"{json_path}.rows.jsonl" if json_path else None
    done: dict[str, dict] = {rec["key"]: rec["row"] for rec in read_jsonl(jsonl)}
    load_start = os.getloadavg()
    t_start = time.time()
    warm_up(settings, proposers)
    rows: list[dict] = []
    out = open(jsonl, "a") if jsonl else None
    n = len(files)
    try:
        for i, path in enumerate(files, 1):
            name, digest = os.path.basename(path), _digest(path)
            jobs = [(f"l2s {s}", s) for s in settings]
            if peer is not None:
                jobs.append((peer_name, None))
            for label, setting in jobs:
                if setting is not None:
                    prop = proposers.get(setting)
                    key = _key(planner=label, file=name, digest=digest, pp=planning_problem,
                               config=config_dicts[setting],
                               checkpoint=prop.checkpoint_id if prop else "")
                else:
                    key = _key(planner=label, file=name, digest=digest, pp=planning_problem,
                               replan_steps=replan_steps, peer=peer_version,
                               horizon=peer.HORIZON_S)
                if key in done:
                    rows.append(done[key])
                    say(f"[{i}/{n}] {name} {label}: done before ({done[key]['outcome']})")
                    continue
                t0 = time.time()
                if setting is not None:
                    row = l2s_row(path, config_dicts[setting], planning_problem,
                                  proposers.get(setting))
                else:
                    row = peer.run_file(path, planning_problem, replan_steps)
                    row["planner"] = peer_name
                rows.append(row)
                if out:
                    out.write(json.dumps({"key": key, "row": row}) + "\n")
                    out.flush()
                rt = row.get("runtime_ms") or []
                say(f"[{i}/{n}] {name} {label}: {row['outcome']}"
                    f"{' (CommonRoad success)' if _is_cr_success(row) else ''}, "
                    f"{len(rt)} cycles, median "
                    f"{np.median(rt) if rt else float('nan'):.2f} ms/cycle, "
                    f"{time.time() - t0:.1f} s")
    finally:
        if out:
            out.close()
    labels = [f"l2s {s}" for s in settings] + ([peer_name] if peer is not None else [])
    table = [summarize(label, [r for r in rows if r["planner"] == label]) for label in labels]
    peer_config = next((r["config"] for r in rows if r["planner"] == peer_name
                        and "config" in r), None)
    result = {
        "table": table, "ratios": ratios(table, peer_name) if peer is not None else {},
        "files": [os.path.basename(f) for f in files],
        "rows": [brief(r) for r in rows],
        "run": {"settings": settings, "peer": peer_name, "peer_version": peer_version,
                "peer_config": peer_config, "planning_problem": planning_problem,
                "replan_steps": replan_steps,
                "checkpoint": (next(iter(proposers.values())).checkpoint_id
                               if proposers else None),
                "wall_s": round(time.time() - t_start, 1),
                "loadavg_start": [round(v, 2) for v in load_start],
                "loadavg_end": [round(v, 2) for v in os.getloadavg()],
                "cpus": os.cpu_count(), "l2s_planner_threads": threads,
                "python": sys.version.split()[0],
                "numpy": np.__version__, "platform": platform.platform()},
    }
    if json_path:
        write_json(json_path, result)
    return result


def main(spec: str, json_path: str | None, settings: str | None, peer: str | None,
         limit: int | None, planning_problem: int | None, replan_steps: int,
         checkpoint: str | None) -> dict:
    names = parse_settings(",".join(DEFAULT_SETTINGS) if settings is None else settings)
    files = scenario_files(spec, limit)
    if not 1 <= replan_steps <= 10:
        raise ValueError(f"--replan-steps must be in [1, 10], got {replan_steps}")
    res = run(files, names, peer, json_path, planning_problem, replan_steps, checkpoint,
              progress=lambda m: print(m, file=sys.stderr, flush=True))
    return res
