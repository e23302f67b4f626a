"""Outcome classes per candidate (`l2s.core.outcomes`): invalid, kinematic, boundary, obstacle,
feasible.

The class is the first failing check in that order, so each candidate gets exactly one
class. A check that can no longer change it is skipped: nothing after an invalid step, no
road-edge corners once a candidate broke a limit or an edge (on real files most candidates
break a limit, and the corners are most of the kernel's work).

- invalid: some step leaves D_Gamma (s off the grid, |d| > the path's half width,
  1 - kappa d below its min_radius_factor) or is not finite;
- kinematic (limits from `Vehicle`, chosen in docs/planner.md "Checks"): a_lon > a_max *
  min(1, v_switch / v) (CommonRoad's longitudinal model), a_lon < -a_max, a_lon^2 + a_lat^2
  > a_max^2, reversing (s_dot < -1e-3), and wherever v >= min_speed: |kappa| > kappa_max,
  |yaw rate| > yaw_rate_max, |kappa_dot| > kappa_dot_max (backward difference in time; the
  first step uses the second step's value);
- boundary: a footprint corner leaves [d_right(s), d_left(s)]. The footprint centre stands
  `Vehicle.no_slip_offset` ahead of the planned point (0: the centre is the planned point;
  CommonRoad's KS model plans the rear axle). Each corner is placed in Cartesian
  coordinates from the planned point's pose and projected onto Gamma (Newton, started at
  the arc length s + along / (1 - kappa d) of the second-order estimate). The estimate
  alone (lateral d + lat - kappa along^2 / (2 (1 - kappa (d + lat))), exact for constant
  curvature) put a front corner 0.25-0.4 m and 0.5 m of arc length off in CHN_Sha-7's
  12 m-radius corner entry, where the curvature under the front corner, 3.8 m ahead of the
  rear axle, is twice the planned point's: plans it passed left the road by CommonRoad's
  check. A
  footprint grown by a tracking margin may already stand beyond the edge at the start (a
  real car driving 10 cm from the kerb): every candidate shares that first step, so each
  may go as far beyond the edge as the start does, at most `start_boundary_slack` (the
  margin; 0 for the paper's suite). The margin never asks more than the start offers, and
  the car's own footprint stays on the road;
- obstacle: collision.py.

With an arrival box (`problem.Arrival`, CommonRoad runs: a positioned goal), a candidate's
steps after its first one inside the box are not checked against Gamma's grid and the road
edges (the run ends there; the map may end just after the goal). The car's limits are still
checked to the horizon: the KS car's preview steering follows the whole plan, and a plan
that swerves after its arrival pulled it off the road before it (DEU_A9-1_2, where a
time-only goal made the box all of Gamma).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from l2s.core.geometry import ReferencePath, RoadBounds, grid_cell, lerp_row, project_point
from l2s.core.outcomes import BOUNDARY, CANDIDATE_CLASSES, FEASIBLE, INVALID, KINEMATIC, OBSTACLE
from l2s.core.vehicle import Vehicle
from l2s.planner.buffers import (ALAT, ALON, COS, CREL, D, KAPPA, KREF, OMKD, S, SD, SIN,
                                      SREL, V, X, Y, pick)
from l2s.planner.problem import NO_ARRIVAL, Arrival

_TOL = 1e-9


CORNER_NEWTON_STEPS = 2     # Newton steps from the second-order estimate (a 0.6 m-off start in a
                            # 12 m-radius turn: 12 um in arc length, 0.04 um laterally)
CORNER_TOL = 1e-4           # m; a corner's arc length this close is close enough
# where the second-order corner estimate is used as it is (reach: the farthest corner's
# distance from the planned point): |kappa| reach <= ESTIMATE_MAX_BEND (its arc-length error,
# R x^3 / 3 with x = reach / R, stays under 3 mm for R >= 80 m) and spread reach^2 <=
# ESTIMATE_MAX_SPREAD (the curvature changing under the footprint moves a corner by about
# spread reach^2 / 2: 1 mm). Straight roads and gentle arcs, the synthetic suite's, skip the
# projection; real corners get it.
ESTIMATE_MAX_BEND = 0.05
ESTIMATE_MAX_SPREAD = 2e-3


def _check(buf, road, path, s0, inv_ds, lim, flags):
    """lim: s_min, s_max, domain half width, min radius factor, a_max, v_switch, kappa_max,
    kappa_dot_max, yaw_rate_max, min_speed, dt, half_length, half_width, no_slip_offset,
    start_boundary_slack, then the arrival box (problem.Arrival's fields, times from the
    cycle's start): the steps after the first inside it skip the grid and road checks."""
    n_grid = road.shape[1] - 1
    s_min, s_max, dom_hw, min_rf = lim[0], lim[1], lim[2], lim[3]
    a_max = lim[4] * (1.0 + _TOL)
    v_switch = lim[5]
    kmax, kdmax, yawmax = lim[6] * (1 + _TOL), lim[7] * (1 + _TOL), lim[8] * (1 + _TOL)
    min_speed, dt, hl, hw = lim[9], lim[10], lim[11], lim[12]
    ahead = lim[13]
    reach = abs(ahead) + hl + hw
    slack_cap = lim[14]
    a_slo, a_shi, a_dlo, a_dhi = lim[15], lim[16], lim[17], lim[18]
    a_tlo, a_thi, a_vlo, a_vhi = lim[19], lim[20], lim[21], lim[22]
    for i in prange(buf.shape[1]):
        invalid = False
        kin = False
        bnd = False
        k_prev = 0.0
        mv_prev = False
        mv0 = False
        slack = 0.0
        arrived = False
        for j in range(buf.shape[2]):
            s, d, omkd, kap = buf[S, i, j], buf[D, i, j], buf[OMKD, i, j], buf[KAPPA, i, j]
            if j > 0 and not arrived:
                tp = (j - 1) * dt        # the previous step arrived: the run ends there
                sp, dp, vp = buf[S, i, j - 1], buf[D, i, j - 1], buf[V, i, j - 1]
                arrived = (sp >= a_slo and sp <= a_shi and dp >= a_dlo and dp <= a_dhi
                           and tp >= a_tlo - _TOL and tp <= a_thi + _TOL
                           and vp >= a_vlo and vp <= a_vhi)
            if not arrived and not (s >= s_min and s <= s_max and abs(d) <= dom_hw
                                    and omkd >= min_rf and np.isfinite(kap)
                                    and np.isfinite(buf[COS, i, j])):
                invalid = True
                break                 # the first class: nothing later can change it
            v, alon, alat = buf[V, i, j], buf[ALON, i, j], buf[ALAT, i, j]
            drive = a_max if v <= v_switch else a_max * v_switch / v
            if alon > drive or alon < -a_max or alon * alon + alat * alat > a_max * a_max:
                kin = True
            if buf[SD, i, j] < -1e-3:
                kin = True
            mv = v >= min_speed
            if mv and (abs(kap) > kmax or abs(kap * v) > yawmax):
                kin = True
            if j == 0:
                mv0 = mv
            else:
                kd = abs(kap - k_prev) / dt
                if kd > kdmax and mv and mv_prev:
                    kin = True
                if j == 1 and mv0 and kd > kdmax:
                    kin = True
            k_prev = kap
            mv_prev = mv
            if arrived or kin or bnd:
                continue              # the corners cannot change the class any more
            # road boundary: the four footprint corners; projected onto Gamma from their
            # second-order estimate unless the estimate is good to millimetres here
            kr, cr, sr = buf[KREF, i, j], buf[CREL, i, j], buf[SREL, i, j]
            px, py, hc, hs = buf[X, i, j], buf[Y, i, j], buf[COS, i, j], buf[SIN, i, j]
            inv_omkd = 1.0 / omkd if omkd != 0.0 else 1e12
            gp, fp = grid_cell((s - s0) * inv_ds, n_grid)
            exact = (abs(kr) * reach > ESTIMATE_MAX_BEND
                     or lerp_row(path, 7, gp, fp) * reach * reach > ESTIMATE_MAX_SPREAD)
            worst = -1e300                    # the corners' largest step beyond an edge
            for sa in (1.0, -1.0):
                lon = ahead + sa * hl
                for sb in (1.0, -1.0):
                    lat = sb * hw
                    along = lon * cr - lat * sr
                    s_c = s + along * inv_omkd
                    if exact:
                        s_c, dc = project_point(path, s0, inv_ds, px + lon * hc - lat * hs,
                                                py + lon * hs + lat * hc, s_c,
                                                CORNER_NEWTON_STEPS, CORNER_TOL)
                    else:
                        dl = d + lon * sr + lat * cr
                        den = 2.0 * (1.0 - kr * dl)
                        dc = dl - (kr * along * along / den if den != 0.0 else 0.0)
                    g, f = grid_cell((s_c - s0) * inv_ds, n_grid)
                    left, right = lerp_row(road, 0, g, f), lerp_row(road, 1, g, f)
                    beyond = max(dc - left, right - dc)
                    if beyond != beyond:          # NaN: beyond everything
                        worst = 1e300
                    elif beyond > worst:
                        worst = beyond
            if j == 0:
                slack = min(max(worst, 0.0), slack_cap)
            if not worst <= slack + _TOL:
                bnd = True
        flags[i, 0] = invalid
        flags[i, 1] = kin
        flags[i, 2] = bnd


_check_serial = njit(cache=True)(_check)
_check_parallel = njit(cache=True, parallel=True)(_check)


def check_limits(path: ReferencePath, vehicle: Vehicle, min_speed: float, dt: float,
                 start_boundary_slack: float = 0.0, arrival: Arrival | None = None
                 ) -> np.ndarray:
    box = NO_ARRIVAL if arrival is None else arrival.as_array()
    return np.concatenate([[path.s_min, path.s_max, path.half_width, path.min_radius_factor,
                            vehicle.a_max, vehicle.v_switch, vehicle.kappa_max,
                            vehicle.kappa_dot_max, vehicle.yaw_rate_max, min_speed, dt,
                            vehicle.half_length, vehicle.half_width, vehicle.no_slip_offset,
                            start_boundary_slack], box])


def check(buf: np.ndarray, path: ReferencePath, road: RoadBounds, limits: np.ndarray
          ) -> np.ndarray:
    """Flags (N, 3): invalid, kinematic, boundary."""
    n = buf.shape[1]
    flags = np.empty((n, 3), dtype=np.bool_)
    fn = pick(_check_serial, _check_parallel, n)
    fn(buf, road.table, path.table, path.s_min, 1.0 / path.ds, limits, flags)
    return flags


def classify(invalid, kinematic, boundary, obstacle) -> np.ndarray:
    """One class per candidate, first failing check wins."""
    classes = np.full(np.shape(invalid), FEASIBLE, dtype=np.int8)
    for flags, code in ((obstacle, OBSTACLE), (boundary, BOUNDARY), (kinematic, KINEMATIC),
                        (invalid, INVALID)):        # the last written (the first check) wins
        classes[flags] = code
    return classes


def class_counts(classes: np.ndarray) -> dict[str, int]:
    counts = np.bincount(classes, minlength=len(CANDIDATE_CLASSES))
    return {name: int(counts[i]) for i, name in enumerate(CANDIDATE_CLASSES)}
