"""Runs: the list, one run's status, outcome and trajectory, and its per-cycle statistics."""
from __future__ import annotations

import json

from fastapi import APIRouter, HTTPException, Query

from services.gateway import schemas as S
from services.gateway.deps import NOT_FOUND, StorageDep

router = APIRouter()


@router.get("/runs", response_model=list[S.RunBrief], summary="List runs")
def list_runs(storage: StorageDep,
              status: str | None = Query(None, pattern="^(queued|running|finished|failed)$"),
              suite_id: str | None = Query(None, max_length=64),
              limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0, le=10 ** 9)):
    return storage.runs(status, suite_id, limit, offset)


@router.get("/runs/{run_id}", response_model=S.RunDetail, responses=NOT_FOUND,
            summary="One run: status, outcome, trajectory")
def get_run(run_id: str, storage: StorageDep):
    row = storage.run(run_id)
    if row is None:
        raise HTTPException(404, f"no run {run_id!r}")
    out = {k: row[k] for k in S.RunBrief.model_fields}
    out.update(scenario=scenario_view(row["scenario"]),
               summary=json.loads(row["summary"]) if row["summary"] else None,
               trajectory=_arrays(json.loads(row["trajectory"])) if row["trajectory"] else None,
               deliveries=storage.deliveries(run_id))
    return out


@router.get("/runs/{run_id}/cycles", response_model=list[dict], responses=NOT_FOUND,
            summary="Per-cycle planner statistics of a run")
def get_cycles(run_id: str, storage: StorageDep):
    if storage.run(run_id) is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return storage.cycles(run_id)


def scenario_view(spec: dict) -> dict:
    """The stored wire form, with the size of an uploaded document instead of the document."""
    if spec["kind"] == "commonroad":
        return {"kind": "commonroad", "name": spec["name"], "xml_bytes": len(spec["xml"])}
    return spec


def _arrays(traj: dict) -> dict:
    """Stored trajectories keep the wire's typed-array form; the API returns plain lists."""
    out = {}
    for k, v in traj.items():
        out[k] = v.get("data") if isinstance(v, dict) and "data" in v else v
    return out
