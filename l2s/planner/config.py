"""Planner configuration: time grid, cost weights, fallbacks. Recorded with every result."""
from __future__ import annotations

import math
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
class ProposalReach:
    """Where an RL proposal may lie relative to the car's state: a target speed within
    [v - decel tau, v + accel tau] and an offset within lateral_min + lateral_rate v tau of
    the car's own (tau the proposal's). `sampling.within_reach` moves a proposal there before
    its neighbourhood is laid around it. Why: on real traffic the agent trained on the
    synthetic suite (every scenario's first obstacle blocks Gamma) proposes a swerve of
    1-2 m and speeds 5-8 m/s away from a slow car's own; at 0-5 m/s no candidate of that
    neighbourhood can steer or accelerate that far, and 531 of 1,172 recorded RL2 cycles fell
    back to uniform sampling (docs/commonroad.md, "The proposal within reach"). It also
    holds what else a CommonRoad run does around a proposal: the fixed neighbourhoods'
    speed spread and the adaptive setting's starting layer. A bad value is a ValueError
    naming `proposal_reach.<field>` when the reach is made."""

    accel: float = 1.5          # m/s^2, mean over tau
    decel: float = 2.5          # m/s^2, mean over tau
    lateral_min: float = 0.1    # m
    lateral_rate: float = 0.033  # of v tau: a mean heading of about 1.9 degrees off Gamma
    steer_share: float = 0.8    # of the curvature-rate limit a lateral move's jerk may use
    # the fixed neighbourhoods' speed offsets times this (RL2's layer 2: +-4.5 m/s instead
    # of +-2.25; RLA widens on its own): with the paper's offsets the 125 neighbours of a
    # proposal within reach missed a feasible speed on 256 of RL2's 513 fallback cycles of
    # the pool's train side (docs/commonroad.md, "The neighbourhood's speeds")
    speed_spread: float = 2.0
    # RLA: a proposal whose target speed lies more than `adaptive_slow_margin` below the
    # fastest it could ask for (min(desired, v + accel tau, the domain's top, a corner's
    # bound)) starts its widening at layer `adaptive_slow_layer` (RL2's rings at once)
    # instead of the proposal alone. The agent for real traffic under-speeds, and RLA, which
    # drives a feasible proposal as it is, ran out of time on 9 pool files that RL2 reaches
    # with the same agent (docs/commonroad.md, "RLA's starting layer"); 0 layers: the
    # paper's start
    adaptive_slow_margin: float = 0.75
    adaptive_slow_layer: int = 2
    # False: neither the speed window nor the offset window, only the steering bound
    # (`steer_share`): the paper's synthetic suite (`STEERING_ONLY_REACH`), whose agent
    # proposes the swerves past a blocking obstacle that the offset window would cut
    windows: bool = True

    def __post_init__(self):
        for name in ("accel", "decel", "lateral_min", "lateral_rate", "steer_share",
                     "speed_spread", "adaptive_slow_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"proposal_reach.{name} must be a finite number >= 0, "
                                 f"got {v!r}")
        if self.speed_spread <= 0:
            raise ValueError(f"proposal_reach.speed_spread must be > 0 (a factor on the "
                             f"neighbourhood's speed offsets), got {self.speed_spread!r}")
        if not isinstance(self.windows, bool):
            raise ValueError(f"proposal_reach.windows must be true or false, got "
                             f"{self.windows!r}")
        layer = self.adaptive_slow_layer
        if isinstance(layer, bool) or not isinstance(layer, int) or layer < 0:
            raise ValueError(f"proposal_reach.adaptive_slow_layer must be a whole number of "
                             f"layers >= 0, got {layer!r}")


# The reach of a synthetic run (every PlannerConfig's default): the proposal's offset kept
# where the lateral quintic's end jerks stay within 0.8 of what the curvature-rate limit
# allows, nothing else moved; the paper's neighbourhoods and RLA's start. Chosen on the
# validation suite (200, seed 0): RL's success with no fallback cycle 89.5 -> 92.0 %, RL1
# 98.5 -> 99.0 %, RL2, RL3 and RLA as before; with the speed window as well, the same;
# with the CommonRoad offset window (`ProposalReach()`), 33 % on the test suite
# (docs/world_model.md, "The proposal within the steering rate on the synthetic suite")
STEERING_ONLY_REACH = ProposalReach(windows=False, speed_spread=1.0, adaptive_slow_layer=0)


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
    # where an RL proposal may lie relative to the car (None: anywhere in the domain, the
    # paper's rule, what a config recorded with "proposal_reach": null replays; a recorded
    # config without the key gets this default); CommonRoad runs set their own
    # (ks_model.planning_config)
    proposal_reach: ProposalReach | None = STEERING_ONLY_REACH
    fallback_setting: str = "B800"
    # s; the longest tau of a uniform grid in a scene's domain (the B settings and every
    # uniform fallback of a CommonRoad run; the agent's proposal keeps its domain's own).
    # None: the domain's own, the paper's 1.5 s; CommonRoad runs use the horizon
    # (ks_model.planning_config; docs/commonroad.md, "Operating envelope")
    scene_grid_tau_max: float | None = None
    brake_deceleration: float = 6.0     # m/s^2 of the last-resort braking trajectory
    verify_with_fcl: bool = True        # exact check of the selected trajectory
    seed: int = 0                       # for the `random` setting

    def __post_init__(self):
        tau = self.scene_grid_tau_max
        if tau is not None and not (isinstance(tau, (int, float)) and not isinstance(tau, bool)
                                    and math.isfinite(tau)
                                    and 0.0 < tau <= self.horizon):
            raise ValueError(f"scene_grid_tau_max must be null or a number of seconds in "
                             f"(0, horizon = {self.horizon:g}], got {tau!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PlannerConfig":
        """The inverse of `to_dict` (the scene message carries a run's config when it is not
        the default, e.g. the KS planning vehicle of a CommonRoad run). Unknown fields
        are a ValueError naming them; missing ones take their defaults."""
        d = dict(d)
        try:
            d["weights"] = CostWeights(**d.get("weights", {}))
            d["vehicle"] = Vehicle(**d.get("vehicle", {}))
            if d.get("proposal_reach") is not None:
                d["proposal_reach"] = ProposalReach(**d["proposal_reach"])
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"planner_config: {exc}") from None
