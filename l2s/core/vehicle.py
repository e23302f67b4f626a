"""Vehicle parameters shared by planner (feasibility, footprint) and simulator (tracking).

Defaults are the CommonRoad BMW 320i (vehicle type 2): geometry, steering and the
longitudinal acceleration limit with its switching speed. The kinematic limits the planner
checks are derived from them; docs/planner.md ("Checks and the decisions behind them") gives
the choices made where CommonRoad gives no number (curvature rate, yaw rate).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass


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
    # where the planned point sits: this far behind the footprint centre, on its axis. 0 for
    # l2s's point model (the centre is planned and does not slip); CommonRoad's kinematic
    # single-track model: the rear axle (b), the point of the car that truly never slips
    no_slip_offset: float = 0.0          # m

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
