"""Suites: submit every setting on n generated scenarios, follow progress and the table."""
from __future__ import annotations

import json

from fastapi import APIRouter, HTTPException

from l2s.net import messages
from l2s.sim.metrics import aggregate, error_summary
from l2s.sim.generator import scenario_name
from services.gateway import schemas as S
from services.gateway.deps import (NOT_FOUND, WRITE, MetricsDep, SettingsDep, StorageDep,
                                   check_candidates, check_queue, over_limit)

router = APIRouter()


@router.post("/suites", status_code=202, response_model=S.SuiteAccepted,
             summary="Submit a suite: every setting on n scenarios", **WRITE)
def post_suite(req: S.SuiteRequest, storage: StorageDep, metrics: MetricsDep,
               settings: SettingsDep) -> S.SuiteAccepted:
    for i, setting in enumerate(req.settings):
        check_candidates(settings, setting, ["body", "settings", i])
    if req.n > settings.max_suite_n:
        raise over_limit(["body", "n"], f"n={req.n}: a suite may have at most "
                                        f"{settings.max_suite_n} scenarios a setting "
                                        "(L2S_MAX_SUITE_N)")
    check_queue(settings, storage, len(req.settings) * req.n)
    suite_id = messages.new_run_id()
    runs = [{"id": messages.new_run_id(), "suite_id": suite_id, "setting": s,
             "scenario": messages.generated_scenario(suite=req.suite, seed=req.seed, index=i),
             "scenario_name": scenario_name(req.suite, req.seed, i),
             "keep_candidates": req.store_candidates}
            for s in req.settings for i in range(req.n)]
    storage.add_runs(runs, {"id": suite_id, "settings": req.settings, "suite": req.suite,
                            "n": req.n, "seed": req.seed})
    metrics.accepted.inc(len(runs))
    return S.SuiteAccepted(suite_id=suite_id, runs=len(runs), status="queued")


@router.get("/suites/{suite_id}", response_model=S.SuiteStatus, responses=NOT_FOUND,
            summary="Suite progress and a paper-style table per setting")
def get_suite(suite_id: str, storage: StorageDep) -> S.SuiteStatus:
    suite = storage.suite(suite_id)
    if suite is None:
        raise HTTPException(404, f"no suite {suite_id!r}")
    rows = storage.suite_runs(suite_id)
    progress: dict[str, int] = {}
    for r in rows:
        progress[r["status"]] = progress.get(r["status"], 0) + 1
    settings_list = json.loads(suite["settings"])
    table = [row for row in (setting_row(s, rows) for s in settings_list) if row is not None]
    done = sum(progress.get(k, 0) for k in ("finished", "failed")) == len(rows)
    return S.SuiteStatus(suite_id=suite_id, suite=suite["suite"], n=suite["n"],
                         seed=suite["seed"], settings=settings_list, total=len(rows),
                         progress=progress, done=done, table=table)


def setting_row(setting: str, rows: list[dict]) -> S.SettingRow | None:
    """One setting's line of the table over its ended runs (None before any ended); a run
    that never drove (rejected, lost) counts as an error episode."""
    details = []
    for r in rows:
        if r["setting"] != setting or r["status"] not in ("finished", "failed"):
            continue
        if r["summary"]:
            d = json.loads(r["summary"])
            d["outcome"] = r["outcome"]
        else:
            d = error_summary(r["scenario_name"] or r["id"], setting, r["reason"] or "failed")
        details.append(d)
    if not details:
        return None
    agg = aggregate(setting, details)
    return S.SettingRow(**{k: agg[k] for k in S.SettingRow.model_fields})
