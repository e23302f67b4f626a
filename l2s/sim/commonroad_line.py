"""Gamma's line through a real map's corners: the smoothest line the route's lanes allow.

A lanelet's centreline turns into a junction's corner with a step in curvature, which Gamma's
1 m smoothing spreads over a few metres only: in DEU_Muc-3_1's left turn the curvature rises
from 0.03 to 0.22 1/m within 3 m (|dkappa/ds| up to 0.09 1/m^2). The KS car takes a corner at
most at CORNER_KAPPA_DOT / |dkappa/ds| (`ks_model.corner_speeds`), 3.4 m/s there, and its
candidates break the curvature-rate limit above ~5 m/s; the goal, 25 m on within 5 s, needs
5 m/s on average from an 11 m/s start. 17 of the 34 files B800 failed on the pool had such a
corner cap of 3.3-5.8 m/s on their route. A driver takes the corner on a wider line, using
the lane's width, and so does Gamma now:

Gamma's points p(s) move along their normals by e(s), chosen by bounded linear least squares
(`box_least_squares`) to make the new line's curvature rate and curvature small:
kappa_new ~ kappa + e'' (linearised, e small against the radius), rows weighted
1 / CORNER_KAPPA_DOT and 1 / yaw_rate_max (the speed each limit allows goes as one over
them), plus a small pull towards e = 0.

Where e may go:
- within the route's lanelets (not their neighbours: a line cut across a multi-lane bend
  weaves through the traffic beside it) less LINE_CLEARANCE_M on each side, so the planned
  footprint with its tracking margin and LINE_SLACK_M more stays in the lanes; where a lane
  is narrower than that, its side allows no move (0 is always allowed): the line is never
  worse off than the lane's centre;
- only at corners (Gamma tighter than CORNER_KAPPA, and CORNER_REACH_M around them): over a
  whole route the solver also stretched a lane change's blend, and USA_US101-22_1's goal, in
  the target lane, was no longer on Gamma; a route without corners keeps its polyline as it is;
- not at the ego's start (START_PIN_M): a car standing in a queue 3 cm beside a moved line
  (DEU_Muc-18_1) found no feasible candidate.

The drivable bounds and every check are then taken along the new line; the verdict stays
CommonRoad's.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import maximum_filter1d

from l2s.core.geometry import reference_path
from l2s.sim import ks_model

LINE_SPACING_M = 0.5      # the line's unknowns e(s) sit this far apart
LINE_SLACK_M = 0.25       # room kept beyond the planned footprint's half width and margin
LINE_CLEARANCE_M = ks_model.planning_vehicle().half_width + LINE_SLACK_M   # 1.205 m
RATE_WEIGHT = 1.0 / ks_model.CORNER_KAPPA_DOT          # per 1/m^2 of dkappa/ds
CURVATURE_WEIGHT = 1.0 / ks_model.ks_vehicle().yaw_rate_max   # per 1/m of kappa
CORNER_KAPPA = 0.02        # 1/m: the line moves only where Gamma bends tighter than 50 m radius,
CORNER_REACH_M = 15.0      # and this far before and after; elsewhere it keeps the lane's centre
START_PIN_M = 1.0         # the line keeps the lane's centre this close to the ego's start
CENTRE_WEIGHT = 0.01      # per m of e: the pull towards the lane centre
OSQP_EPS = 1e-7
OSQP_MAX_ITER = 20000
OSQP_RHO_INTERVAL = 25    # ADMM steps between step-size updates; OSQP's default (0) times them
                          # by the wall clock, and the same file imported 1e-6 m apart run to run


def _difference(n: int, order: int, h: float):
    """The order-th forward difference on n points spaced h, as a sparse (n - order, n)."""
    op = sp.identity(n, format="csr")
    for _ in range(order):
        m = op.shape[0]
        op = (sp.eye(m - 1, m, 1) - sp.eye(m - 1, m)) @ op / h
    return op.tocsr()


def smoothest_line(polyline: np.ndarray, area, start_xy=None,
                   clearance: float = LINE_CLEARANCE_M,
                   spacing: float = LINE_SPACING_M) -> np.ndarray:
    """The polyline (M, 2) moved sideways within `area` (a shapely polygon, the route's
    lanelets) less `clearance`, towards the smallest curvature rate and curvature; points
    `spacing` apart. Within START_PIN_M of `start_xy`'s projection (the ego's start) the line
    stays where it is. Where nothing may move (no corner, no room, fewer than four points)
    the polyline is returned as it is."""
    from l2s.sim.scenario import drivable_bounds

    line = reference_path(polyline, spacing=spacing, extension_m=0.0)
    s = line.s
    n = s.shape[0]
    if n < 4:
        return np.asarray(polyline, float)
    kappa = line.kappa
    bends = np.abs(kappa) > CORNER_KAPPA
    if not bends.any():
        return np.asarray(polyline, float)          # no corner: Gamma as before
    reach = int(np.ceil(CORNER_REACH_M / spacing))
    movable = maximum_filter1d(bends, size=2 * reach + 1, mode="constant", cval=False)
    left, right = drivable_bounds(line, [area], spacing=spacing).at(line, s)
    lo = np.where(movable, np.minimum(right + clearance, 0.0), 0.0)
    hi = np.where(movable, np.maximum(left - clearance, 0.0), 0.0)
    if start_xy is not None:
        s0 = float(line.to_curvilinear(np.array([start_xy[0]]), np.array([start_xy[1]]))[0][0])
        pinned = np.abs(s - s0) <= START_PIN_M
        lo, hi = np.where(pinned, 0.0, lo), np.where(pinned, 0.0, hi)
    if not np.any(hi - lo > 1e-9):
        return np.asarray(polyline, float)          # nothing may move: Gamma as before
    rate = _difference(n, 1, spacing) @ kappa
    a = sp.vstack([RATE_WEIGHT * _difference(n, 3, spacing),
                   CURVATURE_WEIGHT * _difference(n, 2, spacing),
                   CENTRE_WEIGHT * sp.identity(n)]).tocsr()
    b = np.concatenate([-RATE_WEIGHT * rate[1:-1], -CURVATURE_WEIGHT * kappa[1:-1],
                        np.zeros(n)])
    e = box_least_squares(a, b, lo, hi)
    x, y = line.to_cartesian(s, e)
    return np.column_stack([x, y])


def box_least_squares(a, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin ||a e - b||^2 subject to lo <= e <= hi (sparse `a`), by OSQP with its
    active-set polish (commonroad-clcs already brings it; pinned in pyproject.toml). Why not
    scipy's lsq_linear: its iterative inner solver needed 168 s on DEU_A9-1_2's 2.2 km line,
    ill-conditioned by the third difference; a hand-written primal-dual active-set loop
    stalled at 2-6x the optimal cost on the pool's corners. The result is clipped to the box
    (OSQP meets it to its tolerance)."""
    import osqp

    h = sp.triu(a.T @ a, format="csc")
    g = -(a.T @ b)
    n = g.shape[0]
    solver = osqp.OSQP()
    solver.setup(P=h, q=g, A=sp.identity(n, format="csc"), l=lo, u=hi, verbose=False,
                 eps_abs=OSQP_EPS, eps_rel=OSQP_EPS, max_iter=OSQP_MAX_ITER, polish=True,
                 adaptive_rho_interval=OSQP_RHO_INTERVAL)
    result = solver.solve()
    e = np.asarray(result.x, float)
    if e.shape != (n,) or not np.all(np.isfinite(e)):
        return np.zeros(n)                   # no solution: the lane's centre, as before
    return np.clip(e, lo, hi)
