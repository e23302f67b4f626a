"""Reference path Gamma and the curvilinear (Frenet) frame around it.

This is the one place where the planner and the simulator get their geometry from: the
reference path, the Cartesian <-> curvilinear transforms (vectorised over N points), the
curvilinear domain D_Gamma used for the validity check, and lateral road bounds along Gamma.

The path is stored on a uniform arc-length grid so that locating N points is index
arithmetic instead of a search; everything between grid points is linear interpolation.
The forward map is  P(s, d) = r(s) + d * n(s)  with r, n interpolated linearly; the inverse
(`to_curvilinear`) is a Newton solve of exactly that map, so round trips are exact to
numerical precision (not just to the discretisation).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from numba import njit
from scipy.spatial import cKDTree


class GeometryError(ValueError):
    """A reference path or frame request that cannot be honoured (bad input)."""


SPREAD_WINDOW_M = 6.0      # m; beyond the farthest footprint corner of a planned point
ROAD_WINDOW_CELLS = 8      # grid cells either side of the road bounds' windowed extremes
ROAD_WIDE_CELLS = 40       # the same for a whole footprint's reach (8 m on a 0.2 m grid)


def window_extreme(values: np.ndarray, cells: int, extreme) -> np.ndarray:
    """Per grid point, `extreme` (np.min or np.max) of `values` within `cells` either side."""
    padded = np.pad(np.asarray(values, float), cells, mode="edge")
    return extreme(np.lib.stride_tricks.sliding_window_view(padded, 2 * cells + 1), axis=1)


def curvature_spread(kappa: np.ndarray, ds: float, window: float = SPREAD_WINDOW_M
                     ) -> np.ndarray:
    """Per grid point, max |kappa(s') - kappa(s)| over |s' - s| <= window (on the grid)."""
    w = max(int(np.ceil(window / ds)), 1)
    kappa = np.asarray(kappa, float)
    return np.maximum(window_extreme(kappa, w, np.max) - kappa,
                      kappa - window_extreme(kappa, w, np.min))


@dataclass(frozen=True)
class ReferencePath:
    """Gamma sampled on a uniform arc-length grid (extended straight at both ends).

    s = 0 is the first point of the input polyline; the grid runs from -extension to
    length + extension so that obstacles slightly behind the start or past the goal still
    project. `cos`, `sin` are the unit tangent at each grid point. `table` stacks
    x, y, cos, sin, kappa, dkappa, theta and the curvature spread (rows in that order) for
    the compiled kernels; the spread at s is the largest |kappa(s') - kappa(s)| within
    SPREAD_WINDOW_M of it (where the road check may trust its constant-curvature corner
    estimate, `l2s.planner.checks`).
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    dkappa: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    ds: float
    length: float
    half_width: float
    min_radius_factor: float
    table: np.ndarray = field(repr=False, compare=False, default=None)
    _tree: list = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self):
        table = np.ascontiguousarray(np.stack([self.x, self.y, self.cos, self.sin, self.kappa,
                                               self.dkappa, self.theta,
                                               curvature_spread(self.kappa, self.ds)]))
        object.__setattr__(self, "table", table)

    # ------------------------------------------------------------------ lookup
    @property
    def s_min(self) -> float:
        return float(self.s[0])

    @property
    def s_max(self) -> float:
        return float(self.s[-1])

    def locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid index i and fraction f in [0, 1] for arc lengths s (clipped to the grid)."""
        u = (np.asarray(s, dtype=float) - self.s[0]) * (1.0 / self.ds)
        n = self.s.shape[0] - 1
        u = np.clip(u, 0.0, n - 1e-9)
        i = np.asarray(u).astype(np.intp)
        return i, u - i

    @staticmethod
    def lerp(arr: np.ndarray, i: np.ndarray, f: np.ndarray) -> np.ndarray:
        a = arr[i]
        return a + f * (arr[i + 1] - a)

    def frame_at(self, s: np.ndarray) -> dict[str, np.ndarray]:
        """Reference point, tangent (cos, sin), curvature and curvature slope at s."""
        i, f = self.locate(s)
        lp = self.lerp
        return {
            "x": lp(self.x, i, f), "y": lp(self.y, i, f), "cos": lp(self.cos, i, f),
            "sin": lp(self.sin, i, f), "theta": lp(self.theta, i, f),
            "kappa": lp(self.kappa, i, f), "dkappa": lp(self.dkappa, i, f),
        }

    # -------------------------------------------------------------- transforms
    def to_cartesian(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) -> (x, y) for arrays of any (matching) shape."""
        i, f = self.locate(s)
        lp = self.lerp
        d = np.asarray(d, dtype=float)
        return (lp(self.x, i, f) - d * lp(self.sin, i, f),
                lp(self.y, i, f) + d * lp(self.cos, i, f))

    def to_curvilinear(self, x, y, s_hint=None) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) -> (s, d): a start guess (the nearest grid point, or `s_hint` where the
        caller knows the branch, e.g. the ego's last s), then Newton on the forward map.

        Where the path comes close to itself the nearest branch wins (documented limit).
        Points beyond the grid ends get s clipped to the grid, so they fall outside D_Gamma.
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = np.broadcast(x, y).shape
        px = np.ascontiguousarray(np.broadcast_to(x, shape)).ravel()
        py = np.ascontiguousarray(np.broadcast_to(y, shape)).ravel()
        if not (np.all(np.isfinite(px)) and np.all(np.isfinite(py))):
            raise GeometryError("to_curvilinear: x and y must be finite")
        if s_hint is None:
            if not self._tree:
                self._tree.append(cKDTree(np.column_stack([self.x, self.y])))
            _, nearest = self._tree[0].query(np.column_stack([px, py]))
            s0 = self.s[nearest].astype(float)
        else:
            s0 = np.ascontiguousarray(np.broadcast_to(np.asarray(s_hint, float), shape)).ravel()
        s, d = _project(self.table, self.s_min, 1.0 / self.ds, px, py, s0.copy())
        return s.reshape(shape), d.reshape(shape)

    # ------------------------------------------------------------------ domain
    def in_domain(self, s: np.ndarray, d: np.ndarray, kappa: np.ndarray | None = None
                  ) -> np.ndarray:
        """Membership in D_Gamma: s on the grid, |d| <= half_width, and 1 - kappa*d >=
        min_radius_factor (the normals of Gamma do not cross before that offset)."""
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        if kappa is None:
            i, f = self.locate(s)
            kappa = self.lerp(self.kappa, i, f)
        return ((s >= self.s[0]) & (s <= self.s[-1]) & (np.abs(d) <= self.half_width)
                & (1.0 - kappa * d >= self.min_radius_factor))

    def heading_at(self, s: np.ndarray) -> np.ndarray:
        i, f = self.locate(s)
        return self.lerp(self.theta, i, f)


@njit(cache=True, inline="always")
def grid_cell(u, n):
    """Cell index and fraction of a continuous grid coordinate u, clamped to n cells."""
    if u < 0.0:
        u = 0.0
    elif u > n - 1e-9:
        u = n - 1e-9
    i = int(u)
    return i, u - i


@njit(cache=True, inline="always")
def lerp_row(table, row, i, f):
    return table[row, i] + f * (table[row, i + 1] - table[row, i])


@njit(cache=True, inline="always")
def project_point(table, s_min, inv_ds, px, py, s_guess, iters, tol):
    """(s, d) of the point (px, py): Newton from `s_guess` on f(s) = (P - r(s)) . t(s) with r,
    t linearly interpolated (the exact inverse of `to_cartesian`), at most `iters` steps;
    then d = (P - r(s)) . n(s) / |n(s)|^2; it stops once a step is below `tol` m. Started
    from a good guess (the planner's corners), one or two steps reach 0.1 mm."""
    n = table.shape[1] - 1
    s_hi = s_min + n / inv_ds
    sk = s_guess
    for _ in range(iters):
        i, f = grid_cell((sk - s_min) * inv_ds, n)
        rx, ry = lerp_row(table, 0, i, f), lerp_row(table, 1, i, f)
        tc, ts = lerp_row(table, 2, i, f), lerp_row(table, 3, i, f)
        ex, ey = px - rx, py - ry
        resid = ex * tc + ey * ts
        drx = (table[0, i + 1] - table[0, i]) * inv_ds
        dry = (table[1, i + 1] - table[1, i]) * inv_ds
        dtc = (table[2, i + 1] - table[2, i]) * inv_ds
        dts = (table[3, i + 1] - table[3, i]) * inv_ds
        deriv = -(drx * tc + dry * ts) + ex * dtc + ey * dts
        step = resid / deriv if abs(deriv) > 1e-9 else -resid
        step = min(max(step, -5.0), 5.0)
        sk = min(max(sk - step, s_min), s_hi)
        if abs(step) < tol:
            break
    i, f = grid_cell((sk - s_min) * inv_ds, n)
    rx, ry = lerp_row(table, 0, i, f), lerp_row(table, 1, i, f)
    nc, ns = lerp_row(table, 2, i, f), lerp_row(table, 3, i, f)
    return sk, ((px - rx) * -ns + (py - ry) * nc) / (nc * nc + ns * ns)


@njit(cache=True)
def _project(table, s_min, inv_ds, px, py, s):
    """`project_point` for arrays (20 Newton steps at most from the hints in `s`)."""
    d = np.empty_like(s)
    for k in range(px.shape[0]):
        s[k], d[k] = project_point(table, s_min, inv_ds, px[k], py[k], s[k], 20, 1e-12)
    return s, d


def reference_path(points, spacing: float = 0.2, smoothing_m: float = 1.0,
                   extension_m: float = 30.0, half_width: float = 10.0,
                   min_radius_factor: float = 0.1) -> ReferencePath:
    """Build Gamma from a polyline (M x 2): clean, resample, smooth, extend, differentiate.

    Raises GeometryError naming the reason for NaN/inf coordinates, wrong shape, or fewer
    than two distinct points.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise GeometryError(f"reference path: points must have shape (M, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise GeometryError("reference path: points contain NaN or infinite coordinates")
    for name, value in (("spacing", spacing), ("half_width", half_width)):
        if not (np.isfinite(value) and value > 0):
            raise GeometryError(f"reference path: {name} must be positive, got {value}")
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    pts = pts[keep]
    if pts.shape[0] < 2:
        raise GeometryError("reference path: needs at least two distinct points")
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    n = max(int(np.ceil(cum[-1] / spacing)), 1)
    u = np.linspace(0.0, cum[-1], n + 1)
    x = np.interp(u, cum, pts[:, 0])
    y = np.interp(u, cum, pts[:, 1])
    sigma = smoothing_m / (cum[-1] / n)
    if sigma > 0 and n >= 3:
        # point-reflect the ends so straight lines stay exactly straight
        pad = min(n, int(4 * sigma) + 1)
        xp = np.concatenate([2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]])
        yp = np.concatenate([2 * y[0] - y[pad:0:-1], y, 2 * y[-1] - y[-2:-pad - 2:-1]])
        x = gaussian_filter1d(xp, sigma, mode="nearest")[pad:-pad]
        y = gaussian_filter1d(yp, sigma, mode="nearest")[pad:-pad]
        # re-parametrise the smoothed curve by its own arc length
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        n = max(int(np.ceil(cum[-1] / spacing)), 1)
        u = np.linspace(0.0, cum[-1], n + 1)
        x, y = np.interp(u, cum, x), np.interp(u, cum, y)
    length = float(u[-1])
    ds = length / n
    theta = np.unwrap(np.arctan2(np.gradient(y), np.gradient(x)))
    n_ext = int(np.ceil(extension_m / ds))
    k = np.arange(1, n_ext + 1) * ds
    x = np.concatenate([x[0] - k[::-1] * np.cos(theta[0]), x, x[-1] + k * np.cos(theta[-1])])
    y = np.concatenate([y[0] - k[::-1] * np.sin(theta[0]), y, y[-1] + k * np.sin(theta[-1])])
    theta = np.concatenate([np.full(n_ext, theta[0]), theta, np.full(n_ext, theta[-1])])
    s = (np.arange(x.shape[0]) - n_ext) * ds
    kappa = np.gradient(theta, ds)
    if n_ext:
        kappa[:n_ext] = 0.0
        kappa[-n_ext:] = 0.0
    dkappa = np.gradient(kappa, ds)
    return ReferencePath(s=s, x=x, y=y, theta=theta, kappa=kappa, dkappa=dkappa,
                         cos=np.cos(theta), sin=np.sin(theta), ds=ds, length=length,
                         half_width=float(half_width),
                         min_radius_factor=float(min_radius_factor))


STAND_TANGENTIAL = 0.05    # m/s along Gamma; below it the heading is Gamma's (frenet_point)


@njit(cache=True, inline="always")
def parallel_curvature(kappa_ref, one_m_kd):
    """The curvature of the curve parallel to Gamma at the offset with 1 - kappa d =
    one_m_kd (a standing car's, `frenet_point`)."""
    return kappa_ref / one_m_kd if abs(one_m_kd) > 1e-6 else kappa_ref / 1e-6


@njit(cache=True, inline="always")
def frenet_point(table, s0, inv_ds, s, s_dot, s_ddot, d, d_dot, d_ddot):
    """One time-domain Frenet state -> Cartesian kinematics (the single implementation).

    With r'(s)=T, T'=kappa N, N'=-kappa T:
      V = s_dot (1 - kappa d) T + d_dot N
      A = [s_ddot (1-kappa d) - s_dot (kappa' s_dot d + 2 kappa d_dot)] T
          + [kappa s_dot^2 (1 - kappa d) + d_ddot] N
    Curvature = (V x A)/|V|^3, yaw rate = curvature * |V|. Below STAND_TANGENTIAL m/s along
    Gamma the heading is Gamma's and the curvature that of the parallel curve
    (kappa / (1 - kappa d)): a standing car keeps its heading, where the direction of a
    velocity of millimetres per second would turn it across the road (a 2 mm lateral settle
    at standstill turned the footprint by 90 degrees and off the road, DEU_Muc-18).
    Returns x, y, cos, sin (heading), v, a_lon, a_lat, kappa, one_m_kd, kappa_ref,
    cos_rel, sin_rel (heading relative to Gamma), theta_ref.
    """
    i, f = grid_cell((s - s0) * inv_ds, table.shape[1] - 1)
    xr, yr = lerp_row(table, 0, i, f), lerp_row(table, 1, i, f)
    tc, ts = lerp_row(table, 2, i, f), lerp_row(table, 3, i, f)
    kr, dkr, th = lerp_row(table, 4, i, f), lerp_row(table, 5, i, f), lerp_row(table, 6, i, f)
    one_m_kd = 1.0 - kr * d
    vt = s_dot * one_m_kd
    vn = d_dot
    v = np.sqrt(vt * vt + vn * vn)
    at = s_ddot * one_m_kd - s_dot * (dkr * s_dot * d + 2.0 * kr * d_dot)
    an = kr * s_dot * vt + d_ddot
    if vt > STAND_TANGENTIAL:
        inv_v = 1.0 / v
        cr = vt * inv_v
        sr = vn * inv_v
        a_lon = (vt * at + vn * an) * inv_v
        a_lat = (vt * an - vn * at) * inv_v
        kappa = a_lat * inv_v * inv_v
    else:
        cr, sr, a_lon, a_lat = 1.0, 0.0, at, 0.0
        kappa = parallel_curvature(kr, one_m_kd)
    return (xr - d * ts, yr + d * tc, tc * cr - ts * sr, ts * cr + tc * sr, v, a_lon, a_lat,
            kappa, one_m_kd, kr, cr, sr, th)


FRENET_OUTPUTS = ("x", "y", "cos", "sin", "v", "a_lon", "a_lat", "kappa", "one_m_kd",
                  "kappa_ref", "cos_rel", "sin_rel", "theta_ref")


@njit(cache=True)
def _frenet_many(table, s0, inv_ds, s, sd, sdd, d, dd, ddd, out):
    for k in range(s.shape[0]):
        r = frenet_point(table, s0, inv_ds, s[k], sd[k], sdd[k], d[k], dd[k], ddd[k])
        for m in range(13):
            out[m, k] = r[m]


def frenet_to_cartesian_state(path: ReferencePath, s, s_dot, s_ddot, d, d_dot, d_ddot):
    """Vectorised `frenet_point` over arrays of any (broadcastable) shape; returns a dict
    of arrays named as in FRENET_OUTPUTS plus yaw_rate and psi."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                 (s, s_dot, s_ddot, d, d_dot, d_ddot)))
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(a).ravel() for a in arrs]
    out = np.empty((13, flat[0].shape[0]))
    _frenet_many(path.table, path.s_min, 1.0 / path.ds, *flat, out)
    res = {name: out[m].reshape(shape) for m, name in enumerate(FRENET_OUTPUTS)}
    res["yaw_rate"] = res["kappa"] * res["v"]
    res["psi"] = np.arctan2(res["sin"], res["cos"])
    return res


def cartesian_to_frenet_state(path: ReferencePath, x, y, psi, v, a_lon=0.0, kappa=0.0):
    """Cartesian state -> (s, s_dot, s_ddot, d, d_dot, d_ddot), the exact inverse of
    `frenet_to_cartesian_state` (used to start a plan from a tracked/measured state)."""
    s, d = path.to_curvilinear(x, y)
    fr = path.frame_at(s)
    tc, ts, kr, dkr = fr["cos"], fr["sin"], fr["kappa"], fr["dkappa"]
    norm = np.hypot(tc, ts)
    tc, ts = tc / norm, ts / norm
    ux, uy = np.cos(psi), np.sin(psi)
    vx, vy = v * ux, v * uy
    a_lat = kappa * v * v
    ax, ay = a_lon * ux - a_lat * uy, a_lon * uy + a_lat * ux
    vt, vn = vx * tc + vy * ts, -vx * ts + vy * tc
    at, an = ax * tc + ay * ts, -ax * ts + ay * tc
    one_m_kd = 1.0 - kr * d
    s_dot = vt / one_m_kd
    d_dot = vn
    d_ddot = an - kr * s_dot * vt
    s_ddot = (at + s_dot * (dkr * s_dot * d + 2.0 * kr * d_dot)) / one_m_kd
    return s, s_dot, s_ddot, d, d_dot, d_ddot


@dataclass(frozen=True)
class RoadBounds:
    """Drivable area as lateral bounds along Gamma, on the path's own grid: right <= d <= left.

    `table` stacks d_left, d_right and, for the road check's quick accepts
    (`l2s.planner.checks`), the narrowest of them within ROAD_WINDOW_CELLS grid cells either
    side (the smallest d_left and the largest d_right), then the same within ROAD_WIDE_CELLS
    (rows in that order). A corner whose arc length is known to within ROAD_WINDOW_CELLS - 1
    cells (a footprint within ROAD_WIDE_CELLS - 1) reads a bound that holds wherever it
    really is.
    """

    d_left: np.ndarray
    d_right: np.ndarray
    table: np.ndarray = field(repr=False, compare=False, default=None)

    def __post_init__(self):
        left, right = np.asarray(self.d_left, float), np.asarray(self.d_right, float)
        object.__setattr__(self, "table", np.ascontiguousarray(np.stack([
            left, right, window_extreme(left, ROAD_WINDOW_CELLS, np.min),
            window_extreme(right, ROAD_WINDOW_CELLS, np.max),
            window_extreme(left, ROAD_WIDE_CELLS, np.min),
            window_extreme(right, ROAD_WIDE_CELLS, np.max)])))

    @staticmethod
    def constant(path: ReferencePath, d_left: float, d_right: float) -> "RoadBounds":
        if not d_left > d_right:
            raise GeometryError(f"road bounds: d_left ({d_left}) must exceed d_right ({d_right})")
        n = path.s.shape[0]
        return RoadBounds(np.full(n, float(d_left)), np.full(n, float(d_right)))

    def at(self, path: ReferencePath, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i, f = path.locate(s)
        return path.lerp(self.d_left, i, f), path.lerp(self.d_right, i, f)


def arc_lengths(poly: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex of a polyline (M, 2), starting at 0."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])


def polyline_length(poly: np.ndarray) -> float:
    return float(arc_lengths(poly)[-1]) if len(poly) > 1 else 0.0


def resample_polyline(poly: np.ndarray, n: int) -> np.ndarray:
    """n points equally spaced by arc length along the polyline (ends kept)."""
    cum = arc_lengths(poly)
    u = np.linspace(0.0, cum[-1], n)
    return np.column_stack([np.interp(u, cum, poly[:, 0]), np.interp(u, cum, poly[:, 1])])


def drop_repeated_points(poly: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """The polyline without vertices closer than `tol` to their predecessor."""
    keep = np.concatenate([[True], np.hypot(*np.diff(poly, axis=0).T) > tol])
    return poly[keep]


def straight_polyline(length: float, step: float = 5.0, heading: float = 0.0,
                      origin=(0.0, 0.0)) -> np.ndarray:
    u = np.arange(0.0, length + 1e-9, step)
    return np.column_stack([origin[0] + u * np.cos(heading), origin[1] + u * np.sin(heading)])


def arc_polyline(radius: float, length: float, step: float = 1.0, left: bool = True,
                 origin=(0.0, 0.0), heading: float = 0.0) -> np.ndarray:
    """Circular arc of signed direction starting at origin with the given heading."""
    u = np.arange(0.0, length + 1e-9, step)
    sign = 1.0 if left else -1.0
    phi = sign * u / radius
    lx = radius * np.sin(np.abs(phi))
    ly = sign * radius * (1.0 - np.cos(phi))
    c, s = np.cos(heading), np.sin(heading)
    return np.column_stack([origin[0] + c * lx - s * ly, origin[1] + s * lx + c * ly])


def poses_along(path: ReferencePath, s, d) -> np.ndarray:
    """Poses (..., 3) = (x, y, heading) of points at (s, d) heading parallel to Gamma
    (how lane-following traffic is placed and predicted)."""
    s = np.asarray(s, float)
    d = np.broadcast_to(np.asarray(d, float), s.shape)
    x, y = path.to_cartesian(s, d)
    return np.stack([x, y, path.heading_at(s)], axis=-1)
