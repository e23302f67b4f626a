"""Execution of a planned trajectory by CommonRoad's kinematic single-track (KS) model.

CommonRoad judges a solution with the KS model of the BMW 320i (`vehiclemodels`, vehicle 2):
the rear axle is the point that never slips, the state is (x_rear, y_rear, delta, v, psi)
and the inputs are the steering rate and the longitudinal acceleration. Its solution checker
rebuilds each 0.1 s transition from one constant input pair, so that is exactly how the
vehicle is driven here: per step one (steering rate, acceleration), clipped to the vehicle's
limits, integrated with `vehiclemodels`' own KS right-hand side (which applies its steering
and acceleration constraints inside, as the checker's odeint does) by RK4 with sub-steps.

For CommonRoad scenarios the planner plans the rear axle (`ks_vehicle`: `no_slip_offset` =
b, so the footprint stands b ahead of the planned point): for the rear axle l2s's point
model is exact, its heading is the body's and its curvature is tan(delta) / wheelbase. The
tracking controller follows the planned rear-axle trajectory. Steering: feed-forward from
the plan's curvature plus feedback on the rear axle's lateral and heading error, as a
preview over the next 2 s (`_preview_steering_rate`): the steering-rate sequence within
+-0.4 rad/s that minimises W_LAT^2 sum e_lat^2 + W_HEAD^2 sum e_head^2 + W_RATE^2 sum u^2
of the linearised error dynamics, whose first rate is applied. So a curvature change the
steering cannot make in time is begun early instead of late (a car turning in before the
corner rather than running wide after it). W_LAT = 1 1/m and W_HEAD = 1 1/rad weigh 1 m of
lateral error like 1 rad of heading error; W_RATE = 0.05 s/rad keeps the steering calm
where the plan is exact. Speed: the plan's speed at the end of each step (the KS pedal has
no rate limit) plus K_POS per second of the distance the car lags behind the plan.

Per executed step the caller gets the CENTRE state that CommonRoad's KS solution states use
(x, y, psi = heading, v = the KS speed, a) with kappa = the rear axle's curvature and
`delta`, the steering angle the next cycle starts from.
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
from scipy.optimize import lsq_linear

from l2s.core.vehicle import Vehicle
from l2s.planner.config import STEERING_ONLY_REACH, PlannerConfig, ProposalReach

PREVIEW_STEPS = 20    # steering preview: 2 s
W_LAT = 1.0           # 1/m, weight of the predicted lateral error
W_HEAD = 1.0          # 1/rad, weight of the predicted heading error
W_RATE = 0.05         # s/rad, weight of the steering rate
K_POS = 0.5           # 1/s, distance behind the plan -> extra speed
SUBSTEPS = 10         # RK4 sub-steps per 0.1 s (errors ~1e-9 m, far below the checker's 0.02)
MARGIN = 0.98         # keep friction circle and steering angle this far inside their limits
# What the planner of CommonRoad scenarios may propose (measured choices, see ks_vehicle)
PLAN_KAPPA_DOT_MAX = 0.45   # 1/(m s), curvature rate of a candidate
CORNER_KAPPA_DOT = 0.30     # 1/(m s), rate at which Gamma's curvature may change under the car
TRACKING_MARGIN = 0.15      # m, the planned footprint is this much larger on every side
CURVATURE_MIN_SPEED = 1.5   # m/s, curvature limits are checked above it (default: 0.5)
PROPOSAL_SPEED_RATIO = 1.2  # an RL proposal's speed: at most this times the corner-held cap
PROPOSAL_EXIT_HOLD = 5.0    # m, how far past a corner its cap still bounds an RL proposal


@lru_cache(maxsize=1)
def bmw_320i():
    """`vehiclemodels`' BMW 320i (CommonRoad vehicle type 2), loaded once."""
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    return parameters_vehicle2()


def _wheelbase() -> float:
    p = bmw_320i()
    return float(p.a + p.b)


def steering_kappa_dot_bound() -> float:
    """The curvature rate the KS steering always reaches: the rear axle's curvature is
    tan(delta) / l, its rate delta_dot / (l cos^2 delta) >= steering_rate_max / l at every
    delta (0.155 1/(m s) for the BMW 320i)."""
    p = bmw_320i()
    return float(p.steering.v_max) / _wheelbase()


@lru_cache(maxsize=1)
def ks_vehicle() -> Vehicle:
    """The BMW 320i as CommonRoad's KS model drives it: its geometry and limits, the rear axle
    as the planned point (`no_slip_offset` = b) and the steering-rate bound as curvature rate
    (what the executed car can do; the episode checks this footprint)."""
    p = bmw_320i()
    return Vehicle(length=float(p.l), width=float(p.w), wheelbase=_wheelbase(),
                   max_steering=float(p.steering.max), a_max=float(p.longitudinal.a_max),
                   v_switch=float(p.longitudinal.v_switch),
                   kappa_dot_max=steering_kappa_dot_bound(), no_slip_offset=float(p.b))


@lru_cache(maxsize=1)
def planning_vehicle() -> Vehicle:
    """What the planner of a CommonRoad scenario plans with: `ks_vehicle` with the footprint
    grown by TRACKING_MARGIN on every side and the curvature rate PLAN_KAPPA_DOT_MAX.

    Why not the steering bound itself (0.155 1/(m s)): l2s's candidates are the paper's
    quintics, whose lateral move of at least the sampling grid's spacing ends within
    tau <= 1.5 s; their curvature rate is about 60 dd / (tau^3 v^2). On both shared files the
    smallest any B800 candidate needs at the first cycle is 0.17 and 0.31, so with 0.155 every
    run ends in a planner failure at once. The car cannot drive such a plan exactly; the
    preview steering spreads the steering change over a longer time (starting earlier), the
    deviation stays within a few centimetres and the margin keeps it off the road edge and
    the obstacles. Corners of Gamma, where the curvature changes for a long stretch, are
    taken at most at CORNER_KAPPA_DOT / |dkappa/ds| (`corner_speeds`). These numbers (and
    CURVATURE_MIN_SPEED) are, of the combinations tried on the two shared files, the one
    with which B800, B125 and RL reach the goal on both and RL2 on Lohmar (the planner's
    per-step deviation from the plan stays under 6 mm)."""
    m = 2.0 * TRACKING_MARGIN
    veh = ks_vehicle()
    return replace(veh, length=veh.length + m, width=veh.width + m,
                   kappa_dot_max=PLAN_KAPPA_DOT_MAX)


def planning_config(config: PlannerConfig) -> PlannerConfig:
    """`config` for a CommonRoad scenario driven by the KS model: `planning_vehicle`, and
    curvature limits checked from CURVATURE_MIN_SPEED on. Below it a candidate's curvature
    (about d'' / v^2 for its lateral move) and its rate grow without bound while the car
    covers under 0.15 m per step: every lateral correction fails the rate limit, so the
    planner could only stop (it did, in Flensburg's corner); the executor clips the steering
    there and the deviation stays small. The margin may be eaten where the start already eats
    it (`start_boundary_slack`, checks.py): recorded cars drive closer than 15 cm to a road
    edge, and with the full margin four pool files failed at their first cycle. An RL
    proposal is moved within the car's reach (`ProposalReach`; the config's own where it
    has one; the synthetic default, `STEERING_ONLY_REACH`, is replaced like None) before
    its neighbourhood is laid around it. A uniform grid in the scene's domain spans tau to
    the horizon (`scene_grid_tau_max`, the config's own where it has one)."""
    return replace(config, vehicle=planning_vehicle(),
                   min_speed_for_curvature=max(config.min_speed_for_curvature,
                                               CURVATURE_MIN_SPEED),
                   start_boundary_slack=TRACKING_MARGIN,
                   scene_grid_tau_max=(config.horizon if config.scene_grid_tau_max is None
                                       else config.scene_grid_tau_max),
                   proposal_reach=(ProposalReach() if config.proposal_reach in
                                   (None, STEERING_ONLY_REACH) else config.proposal_reach))


def rear_axle(state: dict) -> tuple[float, float]:
    """Rear-axle position of a centre state (the checker's own conversion)."""
    b = bmw_320i().b
    return state["x"] - b * math.cos(state["psi"]), state["y"] - b * math.sin(state["psi"])


def initial_state(x: float, y: float, psi: float, v: float, a: float = 0.0,
                  delta: float = 0.0) -> dict:
    """A centre state with steering angle delta. CommonRoad's initial state has none and its
    checker starts input solutions from delta = 0, so the default is 0."""
    return {"x": float(x), "y": float(y), "psi": float(psi), "v": float(v), "a": float(a),
            "kappa": math.tan(delta) / _wheelbase(), "delta": float(delta)}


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
    hard that the speed would turn negative within the step (l2s does not reverse).

    The friction circle is kept at the NEXT step's start too: the steering angle and speed
    the step ends with must leave v^2 tan|delta| / l inside MARGIN * a_max, or that step
    fails the checker whatever its pedal (`_lateral_at_end`). A limit on the steering angle
    from the speed at the step's start alone let a car that sped up in a long bend end a
    step at 11.8 m/s^2 of lateral acceleration (a_max 11.5): three RLA solutions of the pool
    were refused that way."""
    p = bmw_320i()
    st, lo = p.steering, p.longitudinal
    steer_rate = float(np.clip(steer_rate, st.v_min, st.v_max))
    v, delta = float(x[3]), float(x[2])
    drive = lo.a_max if v <= lo.v_switch else lo.a_max * lo.v_switch / v
    lateral = v * v * math.tan(abs(delta)) / _wheelbase()
    room = math.sqrt(max((MARGIN * lo.a_max) ** 2 - lateral * lateral, 0.0))
    acc_min = max(-lo.a_max, -room, -v / dt)
    acc = float(np.clip(acc, acc_min, max(min(drive, room), acc_min)))
    return _lateral_at_end(delta, v, steer_rate, acc, acc_min, dt)


def steering_angle_cap(v: float) -> float:
    """The largest steering angle at speed v inside MARGIN of the friction circle (lateral
    acceleration v^2 tan(delta) / l) and of the steering limit."""
    p = bmw_320i()
    cap = MARGIN * p.steering.max
    if v > 0.1:
        cap = min(cap, math.atan(MARGIN * p.longitudinal.a_max * _wheelbase() / (v * v)))
    return cap


def _lateral_at_end(delta: float, v: float, steer_rate: float, acc: float, acc_min: float,
                    dt: float) -> tuple[float, float]:
    """(steering rate, acceleration) whose end state keeps |delta| within the cap of its end
    speed: the rate is clipped to reach the cap; where even a full-rate unwind cannot, the
    pedal gives way (at most down to acc_min) until the end speed's cap admits the angle."""
    st = bmw_320i().steering
    cap = steering_angle_cap(max(v + acc * dt, 0.0))
    lo_rate = max(st.v_min, (-cap - delta) / dt)
    hi_rate = min(st.v_max, (cap - delta) / dt)
    if lo_rate <= hi_rate:
        return float(np.clip(steer_rate, lo_rate, hi_rate)), acc
    rate = st.v_max if delta < 0.0 else st.v_min          # unwind at the full rate
    end = min(abs(delta + rate * dt), 0.5 * math.pi - 1e-6)
    v_ok = math.sqrt(MARGIN * bmw_320i().longitudinal.a_max * _wheelbase()
                     / max(math.tan(end), 1e-9))
    return float(rate), float(max(min(acc, (v_ok - v) / dt), acc_min))


def _centre_row(x: np.ndarray, acc: float) -> dict:
    p = bmw_320i()
    xr, yr, delta, v, psi = (float(c) for c in x)
    return {"x": xr + p.b * math.cos(psi), "y": yr + p.b * math.sin(psi), "psi": psi, "v": v,
            "a": float(acc), "kappa": math.tan(delta) / _wheelbase(), "delta": delta}


def to_vector(state: dict) -> np.ndarray:
    """The KS state vector (x_rear, y_rear, delta, v, psi) of a centre state."""
    xr, yr = rear_axle(state)
    return np.array([xr, yr, state["delta"], state["v"], state["psi"]])


def _abreast(traj: dict, px: float, py: float, t_guess: float) -> float:
    """Plan time of the reference point abreast of (px, py): two Newton steps on the
    along-track error, starting from the step's own time."""
    t = t_guess
    t_ref = traj["t"]
    for _ in range(2):
        rx, ry = np.interp(t, t_ref, traj["x"]), np.interp(t, t_ref, traj["y"])
        rpsi, rv = np.interp(t, t_ref, traj["psi"]), np.interp(t, t_ref, traj["v"])
        along = (px - rx) * math.cos(rpsi) + (py - ry) * math.sin(rpsi)
        t = float(np.clip(t + along / max(rv, 0.5), t_ref[0], t_ref[-1]))
    return t


def _preview_steering_rate(delta: float, e_lat: float, e_head: float, traj: dict,
                           t_at: float, dt: float) -> float:
    """Steering rate for the next step from a preview over PREVIEW_STEPS steps: the rate
    sequence (within the steering-rate limit) that minimises the rear axle's predicted
    lateral and heading error from the plan, of which the first is applied.

    Linearised about the plan (curvature kappa_k, steering delta_k = atan(l kappa_k), speed
    v_k): delta' = u, e_head' = v sec^2(delta_k) (delta - delta_k) / l, e_lat' = v e_head;
    per step the rate is held (the steering angle is taken at mid-step). The plan's own
    steering is the feed-forward, the errors' weights are the feedback gains."""
    p = bmw_320i()
    lwb = _wheelbase()
    n = PREVIEW_STEPS
    t_ref = traj["t"]
    t_mid = t_at + dt * (np.arange(n) + 0.5)
    kappa = np.interp(t_mid, t_ref, traj["kappa"])
    speed = np.maximum(np.interp(t_mid, t_ref, traj["v"]), 0.0)
    delta_ref = np.arctan(lwb * kappa)
    gain = dt * speed * (1.0 + (lwb * kappa) ** 2) / lwb
    eye = np.eye(n)
    d_c, d_u = delta, np.zeros(n)          # each quantity: constant + coefficients @ u
    h_c, h_u = e_head, np.zeros(n)
    e_c, e_u = e_lat, np.zeros(n)
    rows, rhs = [], []
    for k in range(n):
        mid_u = d_u + 0.5 * dt * eye[k]
        h2_c = h_c + gain[k] * (d_c - delta_ref[k])
        h2_u = h_u + gain[k] * mid_u
        e_c = e_c + 0.5 * dt * speed[k] * (h_c + h2_c)
        e_u = e_u + 0.5 * dt * speed[k] * (h_u + h2_u)
        h_c, h_u = h2_c, h2_u
        d_u = d_u + dt * eye[k]
        rows += [W_LAT * e_u, W_HEAD * h_u]
        rhs += [-W_LAT * e_c, -W_HEAD * h_c]
    a = np.vstack(rows + [W_RATE * eye])
    b = np.concatenate([np.array(rhs), np.zeros(n)])
    st = p.steering
    return float(lsq_linear(a, b, bounds=(st.v_min, st.v_max), method="bvls").x[0])


def control(x: np.ndarray, traj: dict, t_now: float, dt: float) -> tuple[float, float]:
    """(steering rate, acceleration) for the step from plan time t_now, not yet clipped;
    `traj` is the planned rear-axle trajectory."""
    xr, yr, delta, v, psi = (float(c) for c in x)
    t_ref = traj["t"]
    t_at = _abreast(traj, xr, yr, t_now)
    rx, ry = np.interp(t_at, t_ref, traj["x"]), np.interp(t_at, t_ref, traj["y"])
    rpsi = np.interp(t_at, t_ref, traj["psi"])
    e_lat = -(xr - rx) * math.sin(rpsi) + (yr - ry) * math.cos(rpsi)
    e_head = math.atan2(math.sin(psi - rpsi), math.cos(psi - rpsi))
    rate = _preview_steering_rate(delta, e_lat, e_head, traj, t_at, dt)
    limit = steering_angle_cap(v)     # clip_inputs holds it at the step's end speed too
    rate = float(np.clip(rate, (-limit - delta) / dt, (limit - delta) / dt))
    behind = (t_now - t_at) * max(float(np.interp(t_at, t_ref, traj["v"])), 0.0)
    v_target = float(np.interp(t_now + dt, t_ref, traj["v"])) + K_POS * behind
    return rate, (max(v_target, 0.0) - v) / dt


def track_ks(state: dict, traj: dict, steps: int, dt: float) -> list[dict]:
    """Drive `steps` 0.1 s steps of the planned rear-axle trajectory `traj` from the centre
    state `state` (with its steering angle `delta`); the centre state after each step."""
    x = to_vector(state)
    out = []
    for k in range(steps):
        steer_rate, acc = clip_inputs(x, *control(x, traj, k * dt, dt), dt)
        x = ks_step(x, (steer_rate, acc), dt)
        out.append(_centre_row(x, acc))
    return out


CORNER_BRAKING = 2.0   # m/s^2, deceleration assumed ahead of a corner speed


def proposal_speed_caps(path) -> np.ndarray:
    """The corner caps (on path.s) held PROPOSAL_EXIT_HOLD m past each corner: an RL
    proposal's target speed in a CommonRoad run is at most PROPOSAL_SPEED_RATIO times the
    smaller of this and the desired speed (`max_proposal_speed`).

    Why: the shipped agent, trained on the synthetic roads and their fixed [0, 15] m/s
    domain, proposed 8-10 m/s in Flensburg's 4 m-radius corner; RL2's cheapest neighbour
    left it at 4-6 m/s, and unwinding 0.57 rad of steering at 0.4 rad/s on the way out built a
    1.1 m/s sideways drift no candidate could take back (a planner failure at 6.4 s). With
    this bound (ratio 1.0-1.5 and a hold of 3-8 m all work there) RL and RL2 reach the goal;
    the desired speed itself keeps no hold (held, B800 ran out of time in the same corner)."""
    return corner_speeds(path, CORNER_KAPPA_DOT, exit_hold=PROPOSAL_EXIT_HOLD)


def max_proposal_speed(desired_speed: float, held_cap: float) -> float:
    return PROPOSAL_SPEED_RATIO * min(float(desired_speed), float(held_cap))


def corner_speeds(path, kappa_dot_max: float, braking: float = CORNER_BRAKING,
                  exit_hold: float = 0.0) -> np.ndarray:
    """Speed cap along Gamma (on path.s) at which a steering that turns the curvature at most
    kappa_dot_max per second can follow Gamma's curvature (v |dkappa/ds| <= kappa_dot_max),
    lowered ahead of each corner so that `braking` reaches it and, with `exit_hold`, held for
    that many metres past it (read at the rear axle, the cap rises while the steering is still
    unwinding: speeding up there builds a sideways drift; see `proposal_speed_caps`)."""
    v = kappa_dot_max / np.maximum(np.abs(path.dkappa), 1e-9)
    v = np.minimum(v, 1e3)
    gain = 2.0 * braking * path.ds
    for i in range(v.shape[0] - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + gain))
    lag = int(math.ceil(exit_hold / max(float(path.ds), 1e-9))) if exit_hold > 0 else 0
    held = v.copy()
    for k in range(1, min(lag, v.shape[0] - 1) + 1):
        held[k:] = np.minimum(held[k:], v[:-k])
    return held
