"""Request and response models of the HTTP API (they are the OpenAPI document)."""
from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, StrictBool, Tag,
                      field_validator)

from l2s.core.setting import SettingError, parse_setting

SUITES = ("train", "val", "test")
MAX_XML_CHARS = 20_000_000


def _no_bool(value):
    """JSON true/false is not an integer (pydantic's lax mode would take it as 1/0); an
    integral number such as 3.0 still is, as JSON Schema's `integer` says."""
    if isinstance(value, bool):
        raise ValueError("must be an integer, not a boolean")
    return value


Int = Annotated[int, BeforeValidator(_no_bool)]


def _check_setting(name: str) -> str:
    try:
        parse_setting(name)
    except SettingError as exc:
        raise ValueError(str(exc)) from None
    return name


class GeneratedScenario(BaseModel):
    """A scenario of a generated suite, by suite, seed and index."""

    model_config = ConfigDict(extra="forbid")
    suite: Literal["train", "val", "test"]
    seed: Int = Field(ge=0, le=2 ** 31 - 1)
    index: Int = Field(ge=0, le=99_999)


class CommonRoadScenario(BaseModel):
    """A CommonRoad XML document (2020a format, first planning problem)."""

    model_config = ConfigDict(extra="forbid")
    commonroad_xml: str = Field(min_length=1, max_length=MAX_XML_CHARS)
    name: str | None = Field(default=None, max_length=200, pattern=r"^[\w.\-]+$")


def _scenario_kind(value) -> str:
    """Pick the branch by its distinctive key, so a bad field gets one error, not one per
    branch of the union."""
    if isinstance(value, dict):
        return "commonroad" if "commonroad_xml" in value else "generated"
    return "commonroad" if isinstance(value, CommonRoadScenario) else "generated"


ScenarioSpec = Annotated[Union[Annotated[GeneratedScenario, Tag("generated")],
                               Annotated[CommonRoadScenario, Tag("commonroad")]],
                         Discriminator(_scenario_kind)]


class RunRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    setting: str = Field(description="B800, B605, B236, B125, B1, random, RL, RL1, RL2, RL3, RLA (adaptive), B<n>",
                         max_length=16)
    scenario: ScenarioSpec
    replan_steps: Int = Field(default=1, ge=1, le=10)
    store_candidates: StrictBool = Field(
        default=False, description="store every cycle's candidate set for the viewer (/ui): "
                                   "~4 bytes a pose, 7 poses a candidate (B800: ~23 kB a cycle)")

    @field_validator("setting")
    @classmethod
    def _setting(cls, v: str) -> str:
        return _check_setting(v)


class SuiteRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    settings: list[str] = Field(min_length=1, max_length=10,
                                json_schema_extra={"uniqueItems": True})
    suite: Literal["train", "val", "test"] = "test"
    n: Int = Field(ge=1, le=1000)
    seed: Int = Field(default=0, ge=0, le=2 ** 31 - 1)
    store_candidates: StrictBool = Field(
        default=False, description="store every cycle's candidate set of every run of the "
                                   "suite for the viewer (/ui); see RunRequest")

    @field_validator("settings")
    @classmethod
    def _settings(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("settings must not repeat")
        return [_check_setting(s) for s in v]


class Error(BaseModel):
    detail: Any = Field(description="what was wrong, naming the field or resource")


class Accepted(BaseModel):
    run_id: str
    status: Literal["queued"]


class SuiteAccepted(BaseModel):
    suite_id: str
    runs: int
    status: Literal["queued"]


class RunBrief(BaseModel):
    id: str
    suite_id: str | None
    setting: str
    status: Literal["queued", "running", "finished", "failed"]
    outcome: str | None
    reason: str | None
    simulator: str | None
    planner: str | None
    scenario_name: str | None
    created_at: float
    finished_at: float | None
    keep_candidates: bool = Field(default=False, description="candidate sets stored (viewer)")


class RunDetail(RunBrief):
    scenario: dict
    summary: dict | None
    trajectory: dict | None
    deliveries: int = Field(description="how many simulators delivered a result (1 = exactly once)")


class SettingRow(BaseModel):
    setting: str
    episodes: int
    success_rate: float
    success_rate_no_fallback: float = Field(
        description="the paper's strict success: a run that needed the uniform fallback in any "
                    "cycle counts as a failure")
    collision_rate: float
    boundary_rate: float
    timelimit_rate: float
    planner_failure_rate: float
    error_rate: float
    samples_per_cycle: float
    feasible_share: float
    fallback_cycle_rate: float
    runtime_ms: dict[str, float | None]
    min_obstacle_distance_m: dict[str, float | None]


class SuiteStatus(BaseModel):
    suite_id: str
    suite: str
    n: int
    seed: int
    settings: list[str]
    total: int
    progress: dict[str, int]
    done: bool
    table: list[SettingRow]


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    services: dict[str, list[str]]
    database: str
    bus: str = "ok"      # "ok", or why the Zenoh router is out of reach
