"""What a viewer draws of a scenario: lanelets, Gamma, the goal region, the ego's box and every
obstacle's track, as plain JSON-ready lists (metres, rounded to the centimetre).

The gateway's web viewer rebuilds a run's scenario from the stored spec (generated scenarios
are deterministic, uploads are kept) and serves this, so a finished run replays with its
obstacles moving although no message ever carried their tracks.
"""
from __future__ import annotations

import numpy as np

from l2s.core.vehicle import Vehicle
from l2s.sim.scenario import Scenario, gamma_path


def _xy(a: np.ndarray, decimals: int = 2) -> list:
    return np.round(np.asarray(a, float), decimals).tolist()


def goal_polygon(scenario: Scenario, points: int = 16) -> np.ndarray:
    """The goal region (s and d intervals on Gamma) as a closed polygon (2 * points, 2)."""
    path = scenario.path or gamma_path(scenario.name, scenario.reference)
    g = scenario.goal
    s = np.linspace(max(g.s_lo, 0.0), min(g.s_hi, float(path.s[-1])), points)
    lo = np.stack(path.to_cartesian(s, np.full_like(s, g.d_lo)), axis=-1)
    hi = np.stack(path.to_cartesian(s, np.full_like(s, g.d_hi)), axis=-1)
    return np.vstack([lo, hi[::-1]])


def scene_view(scenario: Scenario, vehicle: Vehicle | None = None) -> dict:
    """The static scene and the obstacle tracks of one scenario; an obstacle's pose at
    episode step k is poses[k - first_step] while 0 <= k - first_step < len(poses), a
    static one's poses[0] at every step."""
    vehicle = vehicle or Vehicle()
    steps = int(round(scenario.time_limit / scenario.dt))
    lanes = [{"id": int(ln.id), "left": _xy(ln.left), "right": _xy(ln.right)}
             for ln in scenario.lanes]
    obstacles = []
    for ob in scenario.obstacles:
        keep = max(0, min(ob.poses.shape[0], steps + 1 - max(ob.first_step, 0)))
        if keep == 0 or ob.first_step > steps:
            continue
        obstacles.append({"id": int(ob.id), "length": round(float(ob.length), 3),
                          "width": round(float(ob.width), 3), "first_step": int(ob.first_step),
                          "poses": np.round(ob.poses[:keep], 3).tolist(),
                          "static": bool(ob.static)})     # static: poses[0] at every step
    pts = [scenario.reference] + [ln.left for ln in scenario.lanes] + \
          [ln.right for ln in scenario.lanes]
    allxy = np.vstack([np.asarray(p, float).reshape(-1, 2) for p in pts])
    e = scenario.ego
    return {
        "name": scenario.name, "dt": float(scenario.dt), "time_limit": float(scenario.time_limit),
        "steps": steps, "lanes": lanes, "reference": _xy(scenario.reference),
        "goal": _xy(goal_polygon(scenario)), "obstacles": obstacles,
        "ego": {"length": float(vehicle.length), "width": float(vehicle.width),
                "x": float(e.x), "y": float(e.y), "psi": float(e.psi), "v": float(e.v)},
        "bounds": _xy(np.concatenate([allxy.min(0), allxy.max(0)])),
    }
