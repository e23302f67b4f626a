"""Outcome classes per candidate (`l2s.core.outcomes`): invalid, kinematic, boundary, obstacle,
feasible.

The class is the first failing check in that order, so each candidate gets exactly one
class. A check that can no longer change it is skipped: nothing after an invalid step, no
road-edge corners for a candidate that broke a limit or once it broke an edge (on real files
most candidates break a limit, and the corners are most of the kernel's work). The car's
limits are checked by the generation kernel as it computes the kinematics
(`generation.breaks_limits`), so a candidate's class is known to be at least kinematic
before this kernel starts.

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
  the car's own footprint stays on the road. A step whose whole footprint clears the road
  by more than its corners' proven extent looks at no corner (`footprint_clears`), and
  where the projection would run, a corner that clears the road by more than the
  estimate's proven error is not projected (the quick accept, QUICK_*); the classes are
  the same (docs/planner.md, "Road boundary");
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

from l2s.core import geometry, outcomes
from l2s.planner import buffers
from l2s.core.geometry import (ROAD_WIDE_CELLS, ROAD_WINDOW_CELLS, SPREAD_WINDOW_M, ReferencePath,
                               RoadBounds, grid_cell, lerp_row, project_point)
from l2s.core.outcomes import BOUNDARY, CANDIDATE_CLASSES, FEASIBLE, INVALID, KINEMATIC, OBSTACLE
from l2s.core.vehicle import Vehicle
from l2s.planner.buffers import (COS, CREL, D, KAPPA, KREF, OMKD, S, SIN, SREL, V, X, Y, pick,
                                 kernel_stamp, refresh_if_stale)
from l2s.planner.problem import NO_ARRIVAL, Arrival

_TOL = 1e-9


CORNER_NEWTON_STEPS = 2     # at most, from the osculating-circle estimate (the second-order one
                            # where that has no bound; from a 0.6 m-off start in a 12 m-radius
                            # turn two steps reach 12 um in arc length, 0.04 um laterally)
CORNER_TOL = 1e-4           # m; a corner's arc length this close is close enough
# where the second-order corner estimate is used as it is (reach: the farthest corner's
# distance from the planned point): |kappa| reach <= ESTIMATE_MAX_BEND (its arc-length error,
# R x^3 / 3 with x = reach / R, stays under 3 mm for R >= 80 m) and spread reach^2 <=
# ESTIMATE_MAX_SPREAD (the curvature changing under the footprint moves a corner by about
# spread reach^2 / 2: 1 mm). Straight roads and gentle arcs, the synthetic suite's, skip the
# projection; real corners get it.
ESTIMATE_MAX_BEND = 0.05
ESTIMATE_MAX_SPREAD = 2e-3
# The quick accept (where the projection would run): the corner's place on the circle that
# osculates Gamma at the planned point, with bounds on how far the exact projection can lie
# from it. Gamma within an arc u of the planned point leaves that circle by at most
# spread u^2 / 2 sideways, and its foot point moves along by about spread u (|d| + u); the
# bounds are twice those, plus the circle's first-order arc-length term and a few
# millimetres for the grid. On 4.6 million projected corners of real files (the two shared
# files and eleven of the pool) the exact projection lay within a third of them. A corner
# that clears the road's narrowest bounds within its arc-length bound (`RoadBounds.table`'s
# windowed rows) by more than its lateral bound is inside whatever the projection says, and
# is not projected: the class is the same, at a fraction of the work.
QUICK_MIN_SCALE = 0.5       # 1 - kappa d at the corner below it: projected
QUICK_LAT_TOL = 5e-3        # m
QUICK_ARC_TOL = 1e-3        # m


@njit(cache=True, inline="always")
def corner_on_circle(s, d, kr, spread, along, perp, spread_m):
    """A footprint corner `along`, `perp` from the planned point (s, d) in Gamma's frame
    there, placed on the circle osculating Gamma at s: its arc length and offset, and bounds
    on their distance from the exact projection (`project_point`). Bounds of 1e300: the
    corner is too far round the circle (or beyond `spread_m`, the window the path's
    curvature spread was taken over) to bound."""
    dl = d + perp
    w = 1.0 - kr * dl
    if w < QUICK_MIN_SCALE:
        return s, dl, 1e300, 1e300
    x = along * kr / w
    dc = dl - along * x / (1.0 + np.sqrt(1.0 + x * x))
    u = abs(along) / w
    if u > spread_m:
        return s, dc, 1e300, 1e300
    e_arc = (2.0 * spread * u * (abs(dl) + u) + abs(x) * x * x / (3.0 * abs(kr) + 1e-300)
             + QUICK_ARC_TOL)
    return s + along / w, dc, e_arc, spread * u * u + QUICK_LAT_TOL


@njit(cache=True, inline="always")
def footprint_clears(road, s0, inv_ds, n_grid, wide, s, d, omkd, kr, spread, cr, sr, lon_max,
                     hw, exact, spread_m):
    """Does the whole footprint at (s, d) clear the road whatever its corners' placement
    says? Every corner lies within |along| <= lon_max |cos_rel| + hw |sin_rel| and
    |across| <= lon_max |sin_rel| + hw |cos_rel| of the planned point in Gamma's frame; the
    corner estimate (`exact` False) or the exact projection (`corner_on_circle`'s bounds)
    then lies within `reach_lat` of d and `reach_arc` of s, and the road's narrowest bounds
    within `wide` m of s (`RoadBounds.table` rows 4-5) must clear d by more than reach_lat."""
    a_max = lon_max * abs(cr) + hw * abs(sr)
    p_max = lon_max * abs(sr) + hw * abs(cr)
    w = 1.0 - abs(kr) * (abs(d) + p_max)
    if w < QUICK_MIN_SCALE or omkd < QUICK_MIN_SCALE:
        return False
    u = a_max / min(w, omkd)
    reach_lat = p_max + abs(kr) * a_max * a_max / (2.0 * w)
    reach_arc = u
    if exact:
        if u > spread_m:
            return False
        x = abs(kr) * u
        reach_lat += spread * u * u + QUICK_LAT_TOL
        reach_arc += (2.0 * spread * u * (abs(d) + p_max + u)
                      + x * x * x / (3.0 * abs(kr) + 1e-300) + QUICK_ARC_TOL)
    if reach_arc > wide:
        return False
    g, f = grid_cell((s - s0) * inv_ds, n_grid)
    return lerp_row(road, 4, g, f) - d > reach_lat and d - lerp_row(road, 5, g, f) > reach_lat


def _check(buf, road, path, s0, inv_ds, lim, kinematic, window, wide, spread_m, flags):
    """lim: s_min, s_max, domain half width, min radius factor, a_max, v_switch, kappa_max,
    kappa_dot_max, yaw_rate_max, min_speed, dt, half_length, half_width, no_slip_offset,
    start_boundary_slack, then the arrival box (problem.Arrival's fields, times from the
    cycle's start, the heading interval as middle and half width): the steps after the
    first inside it skip the grid and road checks.
    kinematic: which candidates broke the car's limits (the generation kernel's verdict).
    window, wide: the arc lengths (m) the road table's windowed rows cover; spread_m: the
    window of the path's curvature spread (arguments, not geometry's constants read at
    compile time: numba's cache would keep a changed one)."""
    n_grid = road.shape[1] - 1
    s_min, s_max, dom_hw, min_rf = lim[0], lim[1], lim[2], lim[3]
    dt, hl, hw = lim[10], lim[11], lim[12]
    ahead = lim[13]
    reach = abs(ahead) + hl + hw
    slack_cap = lim[14]
    a_slo, a_shi, a_dlo, a_dhi = lim[15], lim[16], lim[17], lim[18]
    a_tlo, a_thi, a_vlo, a_vhi = lim[19], lim[20], lim[21], lim[22]
    a_ybinds = lim[24] < np.pi          # the heading interval: middle lim[23], half lim[24]
    a_ycos, a_ysin, a_yhalf = np.cos(lim[23]), np.sin(lim[23]), lim[24]
    lon_max = abs(ahead) + hl
    for i in prange(buf.shape[1]):
        invalid = False
        kin = kinematic[i]
        bnd = False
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
                if arrived and a_ybinds:     # the heading's angle from the interval's middle
                    hc, hs = buf[COS, i, j - 1], buf[SIN, i, j - 1]
                    arrived = abs(np.arctan2(hs * a_ycos - hc * a_ysin,
                                             hc * a_ycos + hs * a_ysin)) <= a_yhalf
            if not arrived and not (s >= s_min and s <= s_max and abs(d) <= dom_hw
                                    and omkd >= min_rf and np.isfinite(kap)
                                    and np.isfinite(buf[COS, i, j])):
                invalid = True
                break                 # the first class: nothing later can change it
            if arrived or kin or bnd:
                continue              # the corners cannot change the class any more
            # road boundary: the four footprint corners; projected onto Gamma from their
            # second-order estimate unless the estimate is good to millimetres here
            kr, cr, sr = buf[KREF, i, j], buf[CREL, i, j], buf[SREL, i, j]
            px, py, hc, hs = buf[X, i, j], buf[Y, i, j], buf[COS, i, j], buf[SIN, i, j]
            inv_omkd = 1.0 / omkd if omkd != 0.0 else 1e12
            gp, fp = grid_cell((s - s0) * inv_ds, n_grid)
            spread = lerp_row(path, 7, gp, fp)
            exact = (abs(kr) * reach > ESTIMATE_MAX_BEND
                     or spread * reach * reach > ESTIMATE_MAX_SPREAD)
            if footprint_clears(road, s0, inv_ds, n_grid, wide, s, d, omkd, kr, spread, cr, sr,
                                lon_max, hw, exact, spread_m):
                continue                      # every corner inside, with room to spare
            worst = -1e300                    # the corners' largest step beyond an edge
            for sa in (1.0, -1.0):
                lon = ahead + sa * hl
                for sb in (1.0, -1.0):
                    lat = sb * hw
                    along = lon * cr - lat * sr
                    s_c = s + along * inv_omkd
                    if exact:
                        s_q, d_q, e_arc, e_lat = corner_on_circle(
                            s, d, kr, spread, along, lon * sr + lat * cr, spread_m)
                        if e_arc <= window:
                            g, f = grid_cell((s_q - s0) * inv_ds, n_grid)
                            if (lerp_row(road, 2, g, f) - d_q > e_lat
                                    and d_q - lerp_row(road, 3, g, f) > e_lat):
                                continue      # inside wherever the projection puts it:
                                              # no part of the first step's slack either
                        s_c, dc = project_point(path, s0, inv_ds, px + lon * hc - lat * hs,
                                                py + lon * hs + lat * hc,
                                                s_q if e_arc < 1e299 else s_c,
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
        flags[i, 3] = arrived


_check_serial = njit(cache=True)(_check)
_check_parallel = njit(cache=True, parallel=True)(_check)


def check_limits(path: ReferencePath, vehicle: Vehicle, min_speed: float, dt: float,
                 start_boundary_slack: float = 0.0, arrival: Arrival | None = None
                 ) -> np.ndarray:
    box = NO_ARRIVAL.tolist() if arrival is None else [getattr(arrival, name) for name in
                                                         Arrival.FIELDS]
    return np.array([path.s_min, path.s_max, path.half_width, path.min_radius_factor,
                     vehicle.a_max, vehicle.v_switch, vehicle.kappa_max, vehicle.kappa_dot_max,
                     vehicle.yaw_rate_max, min_speed, dt, vehicle.half_length,
                     vehicle.half_width, vehicle.no_slip_offset, start_boundary_slack, *box],
                    dtype=float)


def check(buf: np.ndarray, path: ReferencePath, road: RoadBounds, limits: np.ndarray,
          kinematic: np.ndarray) -> np.ndarray:
    """Flags (N, 4): invalid, kinematic (as generation found it), boundary, and whether the
    candidate arrives in the arrival box (a step inside it before the horizon's last; never
    without a box), which the selection prefers (docs/planner.md, "Select")."""
    n = buf.shape[1]
    flags = np.empty((n, 4), dtype=np.bool_)
    fn = pick(_check_serial, _check_parallel, n)
    fn(buf, road.table, path.table, path.s_min, 1.0 / path.ds, limits,
       np.asarray(kinematic, dtype=np.bool_), (ROAD_WINDOW_CELLS - 1) * path.ds,
       (ROAD_WIDE_CELLS - 1) * path.ds, SPREAD_WINDOW_M, flags)
    return flags


def classify(invalid, kinematic, boundary, obstacle) -> np.ndarray:
    """One class per candidate, first failing check wins."""
    flags = [np.asarray(f, np.bool_) for f in (invalid, kinematic, boundary, obstacle)]
    if len({f.shape for f in flags}) != 1 or flags[0].ndim != 1:
        raise ValueError(f"classify needs four flag vectors of one length, got shapes "
                         f"{[f.shape for f in flags]}")
    classes = np.empty(flags[0].shape, dtype=np.int8)
    _classify(*flags, classes)
    return classes


@njit(cache=True)
def _classify(invalid, kinematic, boundary, obstacle, out):
    for i in range(out.shape[0]):
        out[i] = (INVALID if invalid[i] else KINEMATIC if kinematic[i] else
                  BOUNDARY if boundary[i] else OBSTACLE if obstacle[i] else FEASIBLE)


def class_counts(classes: np.ndarray) -> dict[str, int]:
    counts = np.bincount(classes, minlength=len(CANDIDATE_CLASSES))
    return {name: int(counts[i]) for i, name in enumerate(CANDIDATE_CLASSES)}


# the modules whose layout, compiled functions or constants this module's
# kernels use (`_classify` compiles the outcome codes in)
_STAMP = kernel_stamp(buffers, geometry, outcomes)


@njit(cache=True)
def _layout():
    """`_STAMP` as this module's kernels were compiled with it (`buffers.refresh_if_stale`)."""
    return _STAMP


refresh_if_stale(globals(), _layout, _STAMP)
