"""POST /scenarios: one run, stored with its scenario in the start message's form."""
from __future__ import annotations


from fastapi import APIRouter, HTTPException

from l2s.net import messages
from l2s.sim.commonroad_io import load_commonroad_bytes
from l2s.sim.generator import scenario_name
from l2s.sim.scenario import ScenarioError
from services.gateway import schemas as S
from services.gateway.deps import (WRITE, MetricsDep, SettingsDep, StorageDep,
                                   check_candidates, check_queue)

router = APIRouter()


@router.post("/scenarios", status_code=202, response_model=S.Accepted, summary="Submit one run",
             **WRITE)
def post_scenario(req: S.RunRequest, storage: StorageDep, metrics: MetricsDep,
                  settings: SettingsDep) -> S.Accepted:
    check_candidates(settings, req.setting, ["body", "setting"])
    check_queue(settings, storage, 1)
    scenario, name = wire_scenario(req.scenario)
    run_id = messages.new_run_id()
    storage.add_runs([{"id": run_id, "setting": req.setting, "scenario": scenario,
                       "replan_steps": req.replan_steps, "scenario_name": name,
                       "keep_candidates": req.store_candidates}])
    metrics.accepted.inc()
    return S.Accepted(run_id=run_id, status="queued")


def wire_scenario(req: S.GeneratedScenario | S.CommonRoadScenario) -> tuple[dict, str]:
    """The start message's scenario and the scenario's name; an uploaded document is parsed
    here once, so one the simulator could not use is a 422 now, not a failed run later."""
    if isinstance(req, S.GeneratedScenario):
        return (messages.generated_scenario(suite=req.suite, seed=req.seed, index=req.index),
                scenario_name(req.suite, req.seed, req.index))
    label = req.name or messages.UPLOAD_NAME
    xml = req.commonroad_xml.encode()
    try:   # checked as the simulator will build it, without its per-step obstacle tables
        sc = load_commonroad_bytes(xml, label, tables=False)
    except ScenarioError as exc:
        raise HTTPException(422, f"scenario.commonroad_xml: {exc}") from None
    except Exception as exc:   # never a 500 for a document we cannot use
        raise HTTPException(422, f"scenario.commonroad_xml: {label}: cannot use it "
                                 f"({type(exc).__name__})") from None
    return messages.commonroad_scenario(xml=xml, name=label), sc.name
