"""Vehicle parameters shared by planner (feasibility, footprint) and simulator (tracking).

Defaults are the CommonRoad BMW 320i (vehicle type 2): geometry, steering and the
longitudinal acceleration limit with its switching speed. The kinematic limits the planner
checks are derived from them; docs/planner.md ("Checks and the decisions behind them") gives
the choices made where CommonRoad gives no number (curvature rate, yaw rate).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

MAX_SLIP_SINE = 0.95     # no_slip_offset * kappa is clipped here (tighter is no steady turn)


@dataclass(frozen=True)
class Vehicle:
    length: float = 4.508
    width: float = 1.610
    wheelbase: float = 2.578
    max_steering: float = 1.066          # rad
    a_max: float = 11.5                  # m/s^2, friction-circle bound on |a|
    v_switch: float = 7.319              # m/s, above it a_lon <= a_max * v_switch / v
    kappa_dot_max: float = 1.0           # 1/(m s), evasive-manoeuvre limit, docs/planner.md
    yaw_rate_max: float = 1.5            # rad/s, evasive-manoeuvre limit
    # distance from the footprint centre back to the point that never slips: 0 for l2s's point
    # model (the body heads where the centre moves); CommonRoad's KS model: the rear axle, b
    no_slip_offset: float = 0.0          # m
    # how fast the reference path's curvature may change under the vehicle (v |dkappa_ref/ds|,
    # a corner-speed rule for a rate-limited steering); 0: not checked (l2s's point model)
    kappa_ref_dot_max: float = 0.0       # 1/(m s)

    def body_slip(self, kappa):
        """Angle from the body's heading to the centre's course on a path of curvature kappa
        (steady turn: sin(slip) = no_slip_offset * kappa); 0 for the point model."""
        if self.no_slip_offset == 0.0:
            return 0.0 * kappa
        return np.arcsin(np.clip(self.no_slip_offset * kappa, -MAX_SLIP_SINE, MAX_SLIP_SINE))

    @property
    def kappa_max(self) -> float:
        """Curvature of the tightest turn: tan(max steering) / wheelbase (~0.70 1/m)."""
        return math.tan(self.max_steering) / self.wheelbase

    @property
    def half_length(self) -> float:
        return 0.5 * self.length

    @property
    def half_width(self) -> float:
        return 0.5 * self.width

    def to_dict(self) -> dict:
        return asdict(self)


BMW_320I = Vehicle()
