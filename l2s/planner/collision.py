"""Obstacle screening for all candidates, exact verification and clearance.

The screening kernel visits every (candidate, step, obstacle) triple that can matter: per
step, obstacles beyond reach of all candidates' bounding box are dropped at once (on real
traffic most of the obstacles within 100 m are), and candidates that an earlier check already
rejected are not screened (their class is decided; the planner's choice never reads their
cost). For the rest a circle test rules out far pairs, the obstacle's own two axes give the clearance gap (the gap between the
obstacle box and the ego's obstacle-aligned bounding box, a lower bound of the true gap)
and, where both overlap, the ego's two axes complete the separating-axis test. The SAT is
the same compiled function as `l2s.core.boxes.sat_overlap`, which a property test checks
against python-fcl.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from l2s.core import boxes
from l2s.planner import buffers
from l2s.core.boxes import box_distance_scalar, fcl_overlap, sat_gaps
from l2s.core.vehicle import Vehicle
from l2s.planner.buffers import COS, SIN, X, Y, pick, kernel_stamp, refresh_if_stale
from l2s.planner.footprint import trajectory_heading


def _near_obstacles(buf, obs, todo, reach0):
    """Per step, the obstacles that can come within reach of any screened candidate: those
    whose circle meets the candidates' bounding box grown by the ego's reach. (T, K) indices
    and a count per step; the rest cannot touch or cost anything at that step."""
    n_steps, n_obs = buf.shape[2], obs.shape[0]
    idx = np.empty((n_steps, n_obs), dtype=np.int64)
    cnt = np.zeros(n_steps, dtype=np.int64)
    for j in range(n_steps):
        x_lo, x_hi, y_lo, y_hi = np.inf, -np.inf, np.inf, -np.inf
        for i in range(buf.shape[1]):
            if todo[i]:
                x, y = buf[X, i, j], buf[Y, i, j]
                x_lo, x_hi = min(x_lo, x), max(x_hi, x)
                y_lo, y_hi = min(y_lo, y), max(y_hi, y)
        for k in range(n_obs):
            ox, oy = obs[k, j, 0], obs[k, j, 1]
            reach = reach0 + np.sqrt(obs[k, j, 4] ** 2 + obs[k, j, 5] ** 2)
            dx = max(x_lo - ox, 0.0, ox - x_hi)
            dy = max(y_lo - oy, 0.0, oy - y_hi)
            if dx * dx + dy * dy <= reach * reach:        # NaN boxes never pass: skipped
                idx[j, cnt[j]] = k
                cnt[j] += 1
    return idx, cnt


def _screen(buf, obs, todo, ehl, ehw, margin, collide, penalty):
    """obs: (K, T, 6) x, y, cos, sin, half length, half width; `todo`: the candidates to
    screen (the others keep collide False and penalty 0)."""
    reach0 = np.sqrt(ehl * ehl + ehw * ehw) + margin
    inv_m2 = 1.0 / (margin * margin)
    near, n_near = _near_obstacles(buf, obs, todo, reach0)
    for i in prange(buf.shape[1]):
        if not todo[i]:
            continue
        hit = False
        pen = 0.0
        for j in range(buf.shape[2]):
            x, y, c, s = buf[X, i, j], buf[Y, i, j], buf[COS, i, j], buf[SIN, i, j]
            for q in range(n_near[j]):
                k = near[j, q]
                ox, oy, oc, os_, ohl, ohw = (obs[k, j, 0], obs[k, j, 1], obs[k, j, 2],
                                             obs[k, j, 3], obs[k, j, 4], obs[k, j, 5])
                reach = reach0 + np.sqrt(ohl * ohl + ohw * ohw)
                dx, dy = ox - x, oy - y
                if dx * dx + dy * dy > reach * reach:
                    continue
                g1, g2, g3, g4 = sat_gaps(x, y, c, s, ehl, ehw, ox, oy, oc, os_, ohl, ohw)
                gx, gy = max(g3, 0.0), max(g4, 0.0)
                gap = np.sqrt(gx * gx + gy * gy)
                if gap < margin:
                    pen += (margin - gap) * (margin - gap) * inv_m2
                if g1 <= 0.0 and g2 <= 0.0 and g3 <= 0.0 and g4 <= 0.0:
                    hit = True
        collide[i] = hit
        penalty[i] = pen


_near_obstacles = njit(cache=True)(_near_obstacles)
_screen_serial = njit(cache=True)(_screen)
_screen_parallel = njit(cache=True, parallel=True)(_screen)


@njit(cache=True)
def _obstacle_table(poses, dims, tab):
    for k in range(poses.shape[0]):
        hl, hw = 0.5 * dims[k, 0], 0.5 * dims[k, 1]
        for j in range(poses.shape[1]):
            tab[k, j, 0], tab[k, j, 1] = poses[k, j, 0], poses[k, j, 1]
            tab[k, j, 2], tab[k, j, 3] = np.cos(poses[k, j, 2]), np.sin(poses[k, j, 2])
            tab[k, j, 4], tab[k, j, 5] = hl, hw


def obstacle_table(poses: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """(K, T, 6) x, y, cos, sin, half length, half width: what the kernels read (compiled:
    it is built every cycle, and eight array expressions cost 30 us of a 0.6 ms cycle)."""
    tab = np.empty((poses.shape[0], poses.shape[1], 6))
    _obstacle_table(np.ascontiguousarray(poses, dtype=float),
                    np.ascontiguousarray(dims, dtype=float), tab)
    return tab


def screen(buf: np.ndarray, obs_table: np.ndarray, vehicle: Vehicle, margin: float,
           todo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Collision flag (N,) and summed clearance penalty (N,) (before the dt factor) of the
    candidates in `todo` (default: all); the others get False and 0."""
    n = buf.shape[1]
    collide = np.zeros(n, dtype=np.bool_)
    penalty = np.zeros(n)
    todo = np.ones(n, dtype=np.bool_) if todo is None else np.ascontiguousarray(todo, np.bool_)
    if obs_table.shape[0] and todo.any():
        fn = pick(_screen_serial, _screen_parallel, int(todo.sum()))
        fn(buf, obs_table, todo, vehicle.half_length, vehicle.half_width, float(margin),
           collide, penalty)
    return collide, penalty


@njit(cache=True)
def _unresolved_pairs(x, y, c, s, obs, ehl, ehw):
    """(k, t) pairs that neither the circle test nor an obstacle axis separates."""
    out = []
    r_e = np.sqrt(ehl * ehl + ehw * ehw)
    for k in range(obs.shape[0]):
        for j in range(x.shape[0]):
            ox, oy, oc, os_, ohl, ohw = (obs[k, j, 0], obs[k, j, 1], obs[k, j, 2],
                                         obs[k, j, 3], obs[k, j, 4], obs[k, j, 5])
            reach = r_e + np.sqrt(ohl * ohl + ohw * ohw)
            if (ox - x[j]) ** 2 + (oy - y[j]) ** 2 > reach * reach:
                continue
            g1, g2, g3, g4 = sat_gaps(x[j], y[j], c[j], s[j], ehl, ehw, ox, oy, oc, os_, ohl, ohw)
            if g3 <= 0.0 and g4 <= 0.0:
                out.append((k, j))
    return out


def verify_trajectory_fcl(traj: dict, poses: np.ndarray, dims: np.ndarray, obs_table,
                          vehicle: Vehicle, heading=None) -> bool:
    """Exact (python-fcl) collision check of one trajectory; True when collision-free.
    `heading`: as `footprint.trajectory_heading` takes it.

    Pairs that an exact cheap test already separates cannot touch; the rest go to fcl.
    """
    if poses.shape[0] == 0:
        return True
    x, y, psi = traj["x"], traj["y"], traj["psi"]
    c, s = trajectory_heading(traj, heading)
    pairs = _unresolved_pairs(x, y, c, s, obs_table, vehicle.half_length, vehicle.half_width)
    if not pairs:
        return True
    k, t = np.array(pairs).T
    hit = fcl_overlap(x[t], y[t], psi[t], vehicle.length, vehicle.width,
                      poses[k, t, 0], poses[k, t, 1], poses[k, t, 2], dims[k, 0], dims[k, 1])
    return not bool(hit.any())


@njit(cache=True)
def _min_box_distance(x, y, c, s, ehl, ehw, obs):
    """The smallest exact box distance over all (step, obstacle) pairs; a pair whose centre
    distance less both circumradii already exceeds the best so far cannot be nearer."""
    best = np.inf
    r_e = np.sqrt(ehl * ehl + ehw * ehw)
    for k in range(obs.shape[0]):
        for j in range(x.shape[0]):
            ox, oy, ohl, ohw = obs[k, j, 0], obs[k, j, 1], obs[k, j, 4], obs[k, j, 5]
            lower = np.sqrt((ox - x[j]) ** 2 + (oy - y[j]) ** 2) - r_e - np.sqrt(ohl * ohl + ohw * ohw)
            if lower >= best:
                continue
            dist = box_distance_scalar(x[j], y[j], c[j], s[j], ehl, ehw, ox, oy, obs[k, j, 2],
                                       obs[k, j, 3], ohl, ohw)
            if dist < best:
                best = dist
    return best


def trajectory_obstacle_distance(traj: dict, obs_table: np.ndarray, vehicle: Vehicle,
                                 heading=None) -> float | None:
    """Exact minimum distance (m) of one trajectory's footprint to any obstacle; None if none.
    `heading`: as `footprint.trajectory_heading` takes it."""
    if obs_table.shape[0] == 0:
        return None
    c, s = trajectory_heading(traj, heading)
    return float(_min_box_distance(np.asarray(traj["x"], float), np.asarray(traj["y"], float),
                                   c, s, vehicle.half_length,
                                   vehicle.half_width, obs_table))


# the modules whose layout or compiled functions this module's kernels use
_STAMP = kernel_stamp(buffers, boxes)


@njit(cache=True)
def _layout():
    """`_STAMP` as this module's kernels were compiled with it (`buffers.refresh_if_stale`)."""
    return _STAMP


refresh_if_stale(globals(), _layout, _STAMP)
