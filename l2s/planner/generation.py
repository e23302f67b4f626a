"""Jerk-optimal polynomial trajectories in the Frenet frame.

Longitudinal: quartic s(t) from (s0, s_dot0, s_ddot0) to (s_dot = v1, s_ddot = 0) at tau.
Lateral: quintic d(t) from (d0, d_dot0, d_ddot0) to (d1, 0, 0) at tau.
After tau the motion is extended at constant terminal speed and offset up to the horizon.
Evaluating each polynomial at min(t, tau) gives the extension for free: the first and second
derivatives at tau already equal the terminal conditions, only s needs + v1 (t - tau).
The polynomial functions are scalar and compiled, so the candidate kernel (`generate`, one
loop over candidates and steps, parallel for large sets) and the single-trajectory path
(`trajectory`) share one implementation.

The candidate kernel also checks the car's limits (`breaks_limits`; the classes are
checks.py's) as it goes: they read the kinematics it has just computed. Once a candidate
breaks one, its class can only be kinematic or invalid, and the rest of its steps get a
coarse state (`coarse_point`): the exact Frenet state, position and speed, with Gamma's
heading for its own. That is all the domain check still reads of them (the buffer keeps no
accelerations at all: the limits are checked here, where they are computed).
On real files 82-88 % of B800's candidates break a limit, 9 in 10 of them by their second
step (the curvature rate out of a slow or curving start), so most of the kinematics is never
computed.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from l2s.core import geometry
from l2s.planner import buffers
from l2s.core.geometry import (ReferencePath, frenet_point, grid_cell, lerp_row,
                               parallel_curvature)
from l2s.planner.buffers import (COS, CREL, D, FIELDS, KAPPA, KREF, OMKD, S, SIN, SREL, V, X,
                                 Y, pick, kernel_stamp, refresh_if_stale)


def time_grid(horizon: float, dt: float) -> np.ndarray:
    if not (np.isfinite(horizon) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"horizon ({horizon}) and dt ({dt}) must be finite, dt > 0")
    n = int(round(horizon / dt))
    if n < 1 or abs(n * dt - horizon) > 1e-9:
        raise ValueError(f"horizon ({horizon}) must be a positive multiple of dt ({dt})")
    return np.arange(n + 1) * dt


@njit(cache=True)
def quartic_coefficients(s0, v0, a0, v1, tau):
    """c0..c4 of s(t) = sum c_k t^k: s(0)=s0, s'(0)=v0, s''(0)=a0, s'(tau)=v1, s''(tau)=0."""
    big_a = v1 - v0 - a0 * tau
    big_b = -a0
    c3 = (3.0 * big_a - tau * big_b) / (3.0 * tau * tau)
    c4 = (tau * big_b - 2.0 * big_a) / (4.0 * tau * tau * tau)
    return s0, v0, 0.5 * a0, c3, c4


@njit(cache=True)
def quintic_coefficients(d0, dv0, da0, d1, tau):
    """c0..c5 of d(t): d(0)=d0, d'(0)=dv0, d''(0)=da0, d(tau)=d1, d'(tau)=0, d''(tau)=0."""
    h = d1 - d0 - dv0 * tau - 0.5 * da0 * tau * tau
    vd = -dv0 - da0 * tau
    ad = -da0
    t2 = tau * tau
    t3 = t2 * tau
    c3 = (10.0 * h - 4.0 * vd * tau + 0.5 * ad * t2) / t3
    c4 = (-15.0 * h + 7.0 * vd * tau - ad * t2) / (t3 * tau)
    c5 = (6.0 * h - 3.0 * vd * tau + 0.5 * ad * t2) / (t3 * t2)
    return d0, dv0, 0.5 * da0, c3, c4, c5


@njit(cache=True)
def squared_jerk_integrals(c3, c4, q3, q4, q5, tau):
    """Integrals over [0, tau] of s'''(t)^2 and d'''(t)^2 (zero after tau)."""
    a, b = 6.0 * c3, 24.0 * c4
    lon = a * a * tau + a * b * tau ** 2 + b * b * tau ** 3 / 3.0
    a, b, c = 6.0 * q3, 24.0 * q4, 60.0 * q5
    lat = (a * a * tau + a * b * tau ** 2 + (b * b + 2 * a * c) * tau ** 3 / 3.0
           + b * c * tau ** 4 / 2.0 + c * c * tau ** 5 / 5.0)
    return lon, lat


@njit(cache=True, inline="always")
def evaluate_polynomials(c0, c1, c2, c3, c4, q0, q1, q2, q3, q4, q5, v1, tau, t):
    """(s, s_dot, s_ddot, d, d_dot, d_ddot) at time t, with the extension after tau."""
    tt = t if t < tau else tau
    s = c0 + tt * (c1 + tt * (c2 + tt * (c3 + tt * c4))) + v1 * (t - tt)
    sd = c1 + tt * (2.0 * c2 + tt * (3.0 * c3 + tt * (4.0 * c4)))
    sdd = 2.0 * c2 + tt * (6.0 * c3 + tt * (12.0 * c4))
    d = q0 + tt * (q1 + tt * (q2 + tt * (q3 + tt * (q4 + tt * q5))))
    dd = q1 + tt * (2.0 * q2 + tt * (3.0 * q3 + tt * (4.0 * q4 + tt * (5.0 * q5))))
    ddd = 2.0 * q2 + tt * (6.0 * q3 + tt * (12.0 * q4 + tt * (20.0 * q5)))
    return s, sd, sdd, d, dd, ddd


_LIMIT_TOL = 1e-9              # relative: a step exactly at a limit keeps to it


@njit(cache=True, inline="always")
def breaks_limits(j, v, alon, alat, s_dot, kap, k_prev, mv_prev, mv0, lim):
    """Does step j (speed v, accelerations, s_dot, curvature kap; the previous step's
    curvature and whether it moved, and whether step 0 moved) break the car's limits?
    lim: `checks.check_limits`'s array. Returns (broken, moving). Here, beside the kernel
    that inlines it: numba's cache does not notice a change to an inlined function in
    another module."""
    tol = 1.0 + _LIMIT_TOL
    a_max, v_switch = lim[4] * tol, lim[5]
    kmax, kdmax, yawmax = lim[6] * tol, lim[7] * tol, lim[8] * tol
    min_speed, dt = lim[9], lim[10]
    drive = a_max if v <= v_switch else a_max * v_switch / v
    broken = alon > drive or alon < -a_max or alon * alon + alat * alat > a_max * a_max
    if s_dot < -1e-3:
        broken = True
    mv = v >= min_speed
    if mv and (abs(kap) > kmax or abs(kap * v) > yawmax):
        broken = True
    if j > 0:
        kd = abs(kap - k_prev) / dt
        if kd > kdmax and mv and mv_prev:
            broken = True
        if j == 1 and mv0 and kd > kdmax:
            broken = True
    return broken, mv


@njit(cache=True, inline="always")
def coarse_point(buf, i, j, table, s0, inv_ds, s_dot, d, d_dot):
    """Step j of candidate i once its class is decided (a limit broken): position, speed,
    one_m_kd and kappa_ref as `frenet_point` computes them; Gamma's heading and the parallel
    curve's curvature in place of the rest."""
    g, f = grid_cell((buf[S, i, j] - s0) * inv_ds, table.shape[1] - 1)
    tc, ts, kr = lerp_row(table, 2, g, f), lerp_row(table, 3, g, f), lerp_row(table, 4, g, f)
    one_m_kd = 1.0 - kr * d
    vt = s_dot * one_m_kd
    buf[X, i, j] = lerp_row(table, 0, g, f) - d * ts
    buf[Y, i, j] = lerp_row(table, 1, g, f) + d * tc
    buf[COS, i, j] = tc
    buf[SIN, i, j] = ts
    buf[V, i, j] = np.sqrt(vt * vt + d_dot * d_dot)
    buf[KAPPA, i, j] = parallel_curvature(kr, one_m_kd)
    buf[OMKD, i, j] = one_m_kd
    buf[KREF, i, j] = kr
    buf[CREL, i, j] = 1.0
    buf[SREL, i, j] = 0.0


def _generate(goals, ego, t, table, s0, inv_ds, v_des, lim, coarse, buf, terms, kinematic):
    for i in prange(goals.shape[0]):
        d1, v1, tau = goals[i, 0], goals[i, 1], goals[i, 2]
        c0, c1, c2, c3, c4 = quartic_coefficients(ego[0], ego[1], ego[2], v1, tau)
        q0, q1, q2, q3, q4, q5 = quintic_coefficients(ego[3], ego[4], ego[5], d1, tau)
        jlon, jlat = squared_jerk_integrals(c3, c4, q3, q4, q5, tau)
        speed = 0.0
        offset = 0.0
        broken = False
        k_prev = 0.0
        mv_prev = False
        mv0 = False
        for j in range(t.shape[0]):
            s, sd, sdd, d, dd, ddd = evaluate_polynomials(c0, c1, c2, c3, c4, q0, q1, q2, q3,
                                                          q4, q5, v1, tau, t[j])
            buf[S, i, j] = s
            buf[D, i, j] = d
            if broken and coarse:
                coarse_point(buf, i, j, table, s0, inv_ds, sd, d, dd)
            else:
                r = frenet_point(table, s0, inv_ds, s, sd, sdd, d, dd, ddd)
                buf[X, i, j], buf[Y, i, j], buf[COS, i, j], buf[SIN, i, j] = r[0], r[1], r[2], r[3]
                buf[V, i, j] = r[4]            # r[5], r[6]: the accelerations, checked below
                buf[KAPPA, i, j], buf[OMKD, i, j], buf[KREF, i, j] = r[7], r[8], r[9]
                buf[CREL, i, j], buf[SREL, i, j] = r[10], r[11]
                if not broken:
                    broken, mv = breaks_limits(j, r[4], r[5], r[6], sd, r[7], k_prev,
                                               mv_prev, mv0, lim)
                    if j == 0:
                        mv0 = mv
                    k_prev = r[7]
                    mv_prev = mv
            dv = sd - v_des
            speed += dv * dv
            offset += d * d
        dt = t[1] - t[0] if t.shape[0] > 1 else 1.0
        terms[i, 0] = jlat
        terms[i, 1] = jlon
        terms[i, 2] = speed * dt
        terms[i, 3] = offset * dt
        kinematic[i] = broken


_generate_serial = njit(cache=True)(_generate)
_generate_parallel = njit(cache=True, parallel=True)(_generate)


def generate(path: ReferencePath, ego, goals: np.ndarray, t: np.ndarray,
             desired_speed: float, limits: np.ndarray, coarse: bool = True,
             out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All candidates on the time grid: buffer (F, N, T) (see buffers.FIELDS), the terms
    (N, 4) that need the whole series (buffers.TERMS_FROM_GENERATION) and which candidates
    break the car's limits (N,) (`limits`: `checks.check_limits`). With `coarse`, a
    candidate's steps after its first broken limit are coarse (the module's docstring);
    without, every step is worked out (the braking answer, whose cost is reported whatever
    its class, screens its true footprint). `out`: the (F, N, T) buffer to fill (a
    planner's `buffers.Scratch`), else a new one."""
    n = goals.shape[0]
    buf = np.empty((len(FIELDS), n, t.shape[0])) if out is None else out
    if buf.shape != (len(FIELDS), n, t.shape[0]) or buf.dtype != np.float64 \
            or not buf.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape "
                         f"{(len(FIELDS), n, t.shape[0])}, got {buf.dtype} {buf.shape}")
    terms = np.empty((n, 4))
    kinematic = np.empty(n, dtype=np.bool_)
    fn = pick(_generate_serial, _generate_parallel, n)
    fn(np.ascontiguousarray(goals, dtype=float), np.asarray(ego, dtype=float), t, path.table,
       path.s_min, 1.0 / path.ds, float(desired_speed), np.asarray(limits, dtype=float),
       bool(coarse), buf, terms, kinematic)
    return buf, terms, kinematic


TRAJECTORY_FIELDS = ("s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot", "x", "y", "psi", "v",
                     "a", "a_lat", "kappa", "yaw_rate")


@njit(cache=True)
def _trajectory(table, s0, inv_ds, ego, goal, t, out):
    """One goal's trajectory into out (TRAJECTORY_FIELDS, T) in one compiled pass: the
    Frenet series, `frenet_point`'s kinematics, the heading unwrapped along the series."""
    c0, c1, c2, c3, c4 = quartic_coefficients(ego[0], ego[1], ego[2], goal[1], goal[2])
    q0, q1, q2, q3, q4, q5 = quintic_coefficients(ego[3], ego[4], ego[5], goal[0], goal[2])
    two_pi = 2.0 * np.pi
    for j in range(t.shape[0]):
        fr = evaluate_polynomials(c0, c1, c2, c3, c4, q0, q1, q2, q3, q4, q5,
                                  goal[1], goal[2], t[j])
        for m in range(6):
            out[m, j] = fr[m]
        r = frenet_point(table, s0, inv_ds, fr[0], fr[1], fr[2], fr[3], fr[4], fr[5])
        out[6, j], out[7, j] = r[0], r[1]
        psi = np.arctan2(r[3], r[2])
        if j > 0:          # np.unwrap: the step to the previous heading into [-pi, pi]
            step = psi - out[8, j - 1]
            psi = out[8, j - 1] + (step - two_pi * np.round(step / two_pi))
        out[8, j] = psi
        out[9, j], out[10, j], out[11, j], out[12, j] = r[4], r[5], r[6], r[7]
        out[13, j] = r[7] * r[4]


def trajectory(path: ReferencePath, ego, goal, t: np.ndarray) -> dict[str, np.ndarray]:
    """The full trajectory for one goal: Frenet series and Cartesian kinematics (psi
    unwrapped), named as in TRAJECTORY_FIELDS, plus the time grid "t"."""
    out = np.empty((len(TRAJECTORY_FIELDS), t.shape[0]))
    _trajectory(path.table, path.s_min, 1.0 / path.ds, np.asarray(ego, dtype=float),
                np.asarray(goal, dtype=float), t, out)
    traj = {"t": t.copy()}
    for m, name in enumerate(TRAJECTORY_FIELDS):
        traj[name] = out[m]
    return traj


# the modules whose layout or compiled functions this module's kernels use
_STAMP = kernel_stamp(buffers, geometry)


@njit(cache=True)
def _layout():
    """`_STAMP` as this module's kernels were compiled with it (`buffers.refresh_if_stale`)."""
    return _STAMP


refresh_if_stale(globals(), _layout, _STAMP)
