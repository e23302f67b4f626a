"""How the ego executes a planned trajectory for one replanning interval.

- `perfect` (default): the ego is exactly where the trajectory says after k steps.
- `single_track`: a kinematic single-track (bicycle) model about the vehicle centre,
  driven by a feed-forward-plus-feedback tracking controller (curvature + lateral and
  heading error for steering, acceleration + speed error for the pedal), integrated with
  10 sub-steps per 0.1 s; steering and acceleration are clipped to the vehicle's limits.
- `ks`: CommonRoad's kinematic single-track model of the BMW 320i (rear axle = no-slip
  point, steering rate and acceleration held per 0.1 s step, as its solution checker
  rebuilds them): `l2s.sim.ks_model`.
- `auto` (EpisodeConfig's default) picks `ks` for CommonRoad scenarios, whose solutions
  CommonRoad judges with that model, and `perfect` for generated ones.
"""
from __future__ import annotations

import numpy as np

from l2s.core.vehicle import Vehicle

TRACKING_MODES = ("perfect", "single_track", "ks")
AUTO = "auto"
K_LAT, K_HEAD, K_SPEED = 0.15, 0.8, 1.0
SUBSTEPS = 10


def resolve_tracking(mode: str, scenario) -> str:
    """The tracking mode an episode of `scenario` uses for the configured `mode`."""
    if mode != AUTO:
        return mode
    return "ks" if getattr(scenario, "commonroad", None) is not None else "perfect"


def track_single_track(state: dict, traj: dict, steps: int, dt: float, vehicle: Vehicle
                       ) -> list[dict]:
    """Integrate `steps` sim steps; returns the Cartesian state after each one."""
    x, y, psi, v = state["x"], state["y"], state["psi"], state["v"]
    out = []
    h = dt / SUBSTEPS
    t_traj = traj["t"]
    for k in range(steps):
        for m in range(SUBSTEPS):
            tq = (k * SUBSTEPS + m) * h
            rx, ry = np.interp(tq, t_traj, traj["x"]), np.interp(tq, t_traj, traj["y"])
            rpsi = np.interp(tq, t_traj, traj["psi"])
            kap = np.interp(tq, t_traj, traj["kappa"])
            a_ref, v_ref = np.interp(tq, t_traj, traj["a"]), np.interp(tq, t_traj, traj["v"])
            e_lat = -(x - rx) * np.sin(rpsi) + (y - ry) * np.cos(rpsi)
            e_head = np.arctan2(np.sin(psi - rpsi), np.cos(psi - rpsi))
            kappa_cmd = kap - K_LAT * e_lat - K_HEAD * e_head
            delta = np.clip(np.arctan(vehicle.wheelbase * kappa_cmd), -vehicle.max_steering,
                            vehicle.max_steering)
            acc = np.clip(a_ref + K_SPEED * (v_ref - v), -vehicle.a_max, vehicle.a_max)
            kappa = np.tan(delta) / vehicle.wheelbase
            x += v * np.cos(psi) * h
            y += v * np.sin(psi) * h
            psi += v * kappa * h
            v = max(v + acc * h, 0.0)
        out.append({"x": float(x), "y": float(y), "psi": float(psi), "v": float(v),
                    "a": float(acc), "kappa": float(kappa)})
    return out
