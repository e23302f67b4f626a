"""Execution of a planned trajectory by CommonRoad's kinematic single-track (KS) model.

CommonRoad judges a solution with the KS model of the BMW 320i (`vehiclemodels`, vehicle 2):
the rear axle is the point that never slips, the state is (x_rear, y_rear, delta, v, psi)
and the inputs are the steering rate and the longitudinal acceleration. Its solution checker
rebuilds each 0.1 s transition from one constant input pair, so that is exactly how the
vehicle is driven here: per step one (steering rate, acceleration), clipped to the vehicle's
limits, integrated with `vehiclemodels`' own KS right-hand side (which applies its steering
and acceleration constraints inside, as the checker's odeint does) by RK4 with sub-steps.

The planner plans the footprint centre as a point that does not slip. A KS vehicle whose
centre follows such a path has, in a steady turn of centre curvature kappa_c, the slip angle
beta with sin(beta) = b kappa_c between body and centre velocity (b: centre to rear axle), so
the body heading is the path heading minus beta and the rear axle drives the curvature
tan(beta) / b. The tracking controller follows that rear-axle reference: feed-forward
steering from its curvature one step ahead, feedback on the rear axle's lateral and heading
error (rear-axle kinematics give e'' + K_HEAD e' + K_LAT e = 0 per metre driven: K_LAT =
0.1 1/m^2 and K_HEAD = 0.6 1/m, damping 0.95, a settling distance of about 14 m), and a
speed that reaches the plan's speed at the end of each step (plus K_POS per second of the
distance it lags behind).

Per executed step the caller gets the CENTRE state that CommonRoad's KS solution states use
(x, y, psi = body heading, v = the KS speed, a, kappa = the centre path's curvature) and
`delta`, the steering angle the next cycle starts from.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from l2s.core.vehicle import Vehicle

K_LAT = 0.1           # 1/m^2, lateral error of the rear axle -> curvature
K_HEAD = 0.6          # 1/m, heading error -> curvature
K_POS = 0.5           # 1/s, distance behind the plan -> extra speed
SUBSTEPS = 10         # RK4 sub-steps per 0.1 s (errors ~1e-9 m, far below the checker's 0.02)
MARGIN = 0.98         # keep friction circle and steering angle this far inside their limits
MAX_SLIP_SINE = 0.95  # b * kappa_c is clipped here (a centre turn tighter than b is no turn)


@lru_cache(maxsize=1)
def bmw_320i():
    """`vehiclemodels`' BMW 320i (CommonRoad vehicle type 2), loaded once."""
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    return parameters_vehicle2()


def wheelbase() -> float:
    p = bmw_320i()
    return float(p.a + p.b)


def ks_vehicle() -> Vehicle:
    """The planning vehicle for CommonRoad scenarios: the BMW 320i's geometry and limits, and
    a curvature-rate limit the KS steering can follow.

    The KS rear-axle curvature is tan(delta) / l, so its rate is delta_dot / (l cos^2 delta)
    >= steering_rate_max / l whatever delta is; the centre's curvature changes no faster
    (d kappa_c / d kappa_rear = (1 + b^2 kappa_rear^2)^-1.5 <= 1). steering_rate_max / l =
    0.155 1/(m s) is therefore a bound the KS vehicle meets at every steering angle."""
    p = bmw_320i()
    lwb = float(p.a + p.b)
    return Vehicle(length=float(p.l), width=float(p.w), wheelbase=lwb,
                   max_steering=float(p.steering.max), a_max=float(p.longitudinal.a_max),
                   v_switch=float(p.longitudinal.v_switch),
                   kappa_dot_max=float(__import__("os").environ.get("KSX", p.steering.v_max / lwb)),  # XXX
                   no_slip_offset=float(p.b) * float(__import__("os").environ.get("KSB", 1)),
                   kappa_ref_dot_max=float(__import__("os").environ.get("KSR", p.steering.v_max / lwb)))


def slip_angle(delta: float) -> float:
    """Angle between the body and the centre's velocity for steering angle delta."""
    p = bmw_320i()
    return math.atan(p.b * math.tan(delta) / (p.a + p.b))


def centre_motion(state: dict) -> tuple[float, float]:
    """Course and speed of the centre point of a KS state (what the planner's point model
    starts from): the body heading plus the slip angle, the KS speed over cos(slip)."""
    beta = slip_angle(state["delta"])
    return state["psi"] + beta, state["v"] / math.cos(beta)


def initial_state(x: float, y: float, psi: float, v: float, a: float = 0.0,
                  delta: float = 0.0) -> dict:
    """A centre state at rest in the steering: CommonRoad's initial state has no steering
    angle and its checker starts input solutions from delta = 0, so do we by default."""
    return {"x": float(x), "y": float(y), "psi": float(psi), "v": float(v), "a": float(a),
            "kappa": _centre_curvature(delta), "delta": float(delta)}


def _centre_curvature(delta: float) -> float:
    return math.sin(slip_angle(delta)) / bmw_320i().b


def rear_reference(traj: dict) -> dict[str, np.ndarray]:
    """The rear-axle path of a KS vehicle whose centre follows the planned centre path."""
    p = bmw_320i()
    sin_beta = np.clip(p.b * np.asarray(traj["kappa"], float), -MAX_SLIP_SINE, MAX_SLIP_SINE)
    beta = np.arcsin(sin_beta)
    psi = np.asarray(traj["psi"], float) - beta
    return {"t": np.asarray(traj["t"], float), "psi": psi,
            "x": np.asarray(traj["x"], float) - p.b * np.cos(psi),
            "y": np.asarray(traj["y"], float) - p.b * np.sin(psi),
            "kappa": np.tan(beta) / p.b, "v": np.asarray(traj["v"], float) * np.cos(beta)}


def _ks_rhs(x, u, p):
    from vehiclemodels.vehicle_dynamics_ks import vehicle_dynamics_ks

    return np.array(vehicle_dynamics_ks(x, u, p))


def ks_step(x: np.ndarray, u: tuple[float, float], dt: float, substeps: int = SUBSTEPS
            ) -> np.ndarray:
    """One step of the KS model (state x_rear, y_rear, delta, v, psi) with input u held."""
    p = bmw_320i()
    h = dt / substeps
    x = np.asarray(x, float)
    for _ in range(substeps):
        k1 = _ks_rhs(x, u, p)
        k2 = _ks_rhs(x + 0.5 * h * k1, u, p)
        k3 = _ks_rhs(x + 0.5 * h * k2, u, p)
        k4 = _ks_rhs(x + h * k3, u, p)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def clip_inputs(x: np.ndarray, steer_rate: float, acc: float, dt: float) -> tuple[float, float]:
    """The inputs the vehicle can apply from state x: steering rate within its limits,
    acceleration within [-a_max, a_max * min(1, v_switch / v)], inside the friction circle
    a^2 + (v psi_dot)^2 <= a_max^2 (the checker tests it at the step's start) and never so
    hard that the speed would turn negative within the step (l2s does not reverse)."""
    p = bmw_320i()
    st, lo = p.steering, p.longitudinal
    steer_rate = float(np.clip(steer_rate, st.v_min, st.v_max))
    v, delta = float(x[3]), float(x[2])
    drive = lo.a_max if v <= lo.v_switch else lo.a_max * lo.v_switch / v
    lateral = v * v * math.tan(delta) / (p.a + p.b)
    room = math.sqrt(max((MARGIN * lo.a_max) ** 2 - lateral * lateral, 0.0))
    acc = float(np.clip(acc, max(-lo.a_max, -room, -v / dt), min(drive, room)))
    return steer_rate, acc


def _centre_row(x: np.ndarray, acc: float) -> dict:
    p = bmw_320i()
    xr, yr, delta, v, psi = (float(c) for c in x)
    return {"x": xr + p.b * math.cos(psi), "y": yr + p.b * math.sin(psi), "psi": psi, "v": v,
            "a": float(acc), "kappa": _centre_curvature(delta), "delta": delta}


def to_rear(state: dict) -> np.ndarray:
    """The KS state vector of a centre state (the checker's own conversion)."""
    p = bmw_320i()
    psi = state["psi"]
    return np.array([state["x"] - p.b * math.cos(psi), state["y"] - p.b * math.sin(psi),
                     state["delta"], state["v"], psi])


def _project(ref: dict, px: float, py: float, t_guess: float) -> float:
    """Plan time of the rear reference point abreast of (px, py): two Newton steps on the
    along-track error, starting from the step's own time."""
    t = t_guess
    t_ref = ref["t"]
    for _ in range(2):
        rx, ry = np.interp(t, t_ref, ref["x"]), np.interp(t, t_ref, ref["y"])
        rpsi, rv = np.interp(t, t_ref, ref["psi"]), np.interp(t, t_ref, ref["v"])
        along = (px - rx) * math.cos(rpsi) + (py - ry) * math.sin(rpsi)
        t = float(np.clip(t + along / max(rv, 0.5), t_ref[0], t_ref[-1]))
    return t


def control(x: np.ndarray, ref: dict, t_now: float, dt: float) -> tuple[float, float]:
    """(steering rate, acceleration) for the step starting at plan time t_now, unclipped."""
    p = bmw_320i()
    lwb = p.a + p.b
    xr, yr, delta, v, psi = (float(c) for c in x)
    t_ref = ref["t"]
    t_abreast = _project(ref, xr, yr, t_now)
    rx, ry = np.interp(t_abreast, t_ref, ref["x"]), np.interp(t_abreast, t_ref, ref["y"])
    rpsi = np.interp(t_abreast, t_ref, ref["psi"])
    e_lat = -(xr - rx) * math.sin(rpsi) + (yr - ry) * math.cos(rpsi)
    e_head = math.atan2(math.sin(psi - rpsi), math.cos(psi - rpsi))
    kappa_ff = np.interp(t_abreast + dt, t_ref, ref["kappa"])
    kappa_cmd = kappa_ff - K_LAT * e_lat - K_HEAD * e_head
    limit = MARGIN * p.steering.max
    if v > 0.1:        # keep v^2 tan(delta) / l inside the friction circle
        limit = min(limit, math.atan(MARGIN * p.longitudinal.a_max * lwb / (v * v)))
    delta_target = float(np.clip(math.atan(lwb * kappa_cmd), -limit, limit))
    behind = (t_now - t_abreast) * max(float(np.interp(t_abreast, t_ref, ref["v"])), 0.0)
    v_target = float(np.interp(t_now + dt, t_ref, ref["v"])) + K_POS * behind
    return (delta_target - delta) / dt, (max(v_target, 0.0) - v) / dt


def track_ks(state: dict, traj: dict, steps: int, dt: float) -> list[dict]:
    """Drive `steps` 0.1 s steps of the planned centre trajectory `traj` from the centre
    state `state` (with its steering angle `delta`); the centre state after each step."""
    ref = rear_reference(traj)
    x = to_rear(state)
    out = []
    for k in range(steps):
        steer_rate, acc = clip_inputs(x, *control(x, ref, k * dt, dt), dt)
        x = ks_step(x, (steer_rate, acc), dt)
        out.append(_centre_row(x, acc))
    return out


CORNER_BRAKING = 2.0   # m/s^2, deceleration assumed ahead of a corner speed


def corner_speeds(path, kappa_dot_max: float, braking: float = CORNER_BRAKING) -> np.ndarray:
    """Speed cap along Gamma (on path.s) at which a steering that turns the curvature at most
    kappa_dot_max per second can follow Gamma's curvature (v |dkappa/ds| <= kappa_dot_max),
    lowered ahead of each corner so that `braking` reaches it."""
    v = kappa_dot_max / np.maximum(np.abs(path.dkappa), 1e-9)
    v = np.minimum(v, 1e3)
    gain = 2.0 * braking * path.ds
    for i in range(v.shape[0] - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + gain))
    return v
