"""Planner configuration: time grid, cost weights, fallbacks. Recorded with every result."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from l2s.core.vehicle import Vehicle


@dataclass(frozen=True)
class CostWeights:
    """Weights of the named cost terms (see l2s/planner/cost.py for the terms)."""

    jerk_lat: float = 0.005
    jerk_lon: float = 0.005
    speed: float = 1.0
    offset: float = 1.0
    clearance: float = 100.0


@dataclass(frozen=True)
class PlannerConfig:
    horizon: float = 3.0
    dt: float = 0.1
    weights: CostWeights = field(default_factory=CostWeights)
    vehicle: Vehicle = field(default_factory=Vehicle)
    clearance_margin: float = 2.0       # m; gaps beyond it cost nothing
    min_speed_for_curvature: float = 0.5  # m/s; curvature limits are checked above it
    # m; how far a margin-grown footprint may stand beyond the road edge where the start
    # already does (checks.py); 0: never
    start_boundary_slack: float = 0.0
    fallback_setting: str = "B800"
    brake_deceleration: float = 6.0     # m/s^2 of the last-resort braking trajectory
    verify_with_fcl: bool = True        # exact check of the selected trajectory
    seed: int = 0                       # for the `random` setting

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PlannerConfig":
        """The inverse of `to_dict` (the scene message carries a run's config when it is not
        the default, e.g. the KS planning vehicle of a CommonRoad run). Unknown or missing
        fields are a ValueError naming them."""
        d = dict(d)
        try:
            d["weights"] = CostWeights(**d.get("weights", {}))
            d["vehicle"] = Vehicle(**d.get("vehicle", {}))
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"planner_config: {exc}") from None
