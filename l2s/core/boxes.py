"""Oriented rectangles (vehicle footprints): overlap, distance, exact fcl verification.

Boxes are given by centre (x, y), heading as (cos, sin) and half extents (hl, hw). Each test
exists once, as a compiled scalar function that the planner's kernels call per pair, and as
a NumPy ufunc built from it (`sat_overlap`, `box_distance`) that broadcasts over any shape.
Touching boxes count as overlapping (closed sets), as python-fcl reports for exact touches.
"""
from __future__ import annotations

import numpy as np
from numba import njit, vectorize

_SIG = ["float64(" + ", ".join(["float64"] * 12) + ")"]


@njit(cache=True, inline="always")
def sat_gaps(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
    """Separation along the four candidate axes (A's two, then B's two); a box pair overlaps
    iff all four are <= 0 (separating-axis theorem for rectangles)."""
    dx = bx - ax
    dy = by - ay
    cd = abs(ac * bc + as_ * bs)   # |cos(psi_b - psi_a)|
    sd = abs(as_ * bc - ac * bs)   # |sin(psi_b - psi_a)|
    g1 = abs(dx * ac + dy * as_) - (ahl + bhl * cd + bhw * sd)
    g2 = abs(-dx * as_ + dy * ac) - (ahw + bhl * sd + bhw * cd)
    g3 = abs(dx * bc + dy * bs) - (bhl + ahl * cd + ahw * sd)
    g4 = abs(-dx * bs + dy * bc) - (bhw + ahl * sd + ahw * cd)
    return g1, g2, g3, g4


@njit(cache=True, inline="always")
def sat_overlap_scalar(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
    g1, g2, g3, g4 = sat_gaps(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw)
    return g1 <= 0.0 and g2 <= 0.0 and g3 <= 0.0 and g4 <= 0.0


@njit(cache=True, inline="always")
def _point_box(px, py, bx, by, bc, bs, bhl, bhw):
    dx, dy = px - bx, py - by
    lx = max(abs(dx * bc + dy * bs) - bhl, 0.0)
    ly = max(abs(-dx * bs + dy * bc) - bhw, 0.0)
    return np.sqrt(lx * lx + ly * ly)


@njit(cache=True)
def box_distance_scalar(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
    """Euclidean distance between two filled rectangles, 0 where they overlap. For disjoint
    convex polygons the closest pair involves a vertex of one of them, so the minimum of the
    eight vertex-to-box distances is exact."""
    if sat_overlap_scalar(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
        return 0.0
    best = np.inf
    for sa in (1.0, -1.0):
        for sb in (1.0, -1.0):
            px = ax + ac * sa * ahl - as_ * sb * ahw
            py = ay + as_ * sa * ahl + ac * sb * ahw
            best = min(best, _point_box(px, py, bx, by, bc, bs, bhl, bhw))
            qx = bx + bc * sa * bhl - bs * sb * bhw
            qy = by + bs * sa * bhl + bc * sb * bhw
            best = min(best, _point_box(qx, qy, ax, ay, ac, as_, ahl, ahw))
    return best


@vectorize(["boolean(" + ", ".join(["float64"] * 12) + ")"], cache=True)
def sat_overlap(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
    """Ufunc: True where the two boxes overlap or touch (broadcasts over any shape)."""
    return sat_overlap_scalar(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw)


@vectorize(_SIG, cache=True)
def box_distance(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw):
    """Ufunc: distance between the two boxes (0 where they overlap)."""
    return box_distance_scalar(ax, ay, ac, as_, ahl, ahw, bx, by, bc, bs, bhl, bhw)


def box_corners(x, y, c, s, hl, hw):
    """Corners (..., 4, 2) in counter-clockwise order (for drawing and fcl-free checks)."""
    x, y, c, s, hl, hw = np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, c, s, hl, hw)))
    lx = np.stack([hl, -hl, -hl, hl], axis=-1)
    ly = np.stack([hw, hw, -hw, -hw], axis=-1)
    cx = x[..., None] + c[..., None] * lx - s[..., None] * ly
    cy = y[..., None] + s[..., None] * lx + c[..., None] * ly
    return np.stack([cx, cy], axis=-1)


def fcl_overlap(ax, ay, apsi, al, aw, bx, by, bpsi, bl, bw) -> np.ndarray:
    """Exact overlap via python-fcl for 1-D arrays of pairs (full lengths and widths).

    About 10 us per pair from Python, so callers use it only for the few pairs that the
    cheap exact tests cannot separate.
    """
    import fcl

    arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in
                                   (ax, ay, apsi, al, aw, bx, by, bpsi, bl, bw)))
    out = np.zeros(arrays[0].shape[0], dtype=bool)
    req = fcl.CollisionRequest()
    for k, (xa, ya, pa, la, wa, xb, yb, pb, lb, wb) in enumerate(zip(*arrays)):
        oa = fcl.CollisionObject(fcl.Box(la, wa, 1.0), _tf(xa, ya, pa))
        ob = fcl.CollisionObject(fcl.Box(lb, wb, 1.0), _tf(xb, yb, pb))
        out[k] = fcl.collide(oa, ob, req, fcl.CollisionResult()) > 0
    return out


def _tf(x, y, psi):
    import fcl

    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fcl.Transform(rot, np.array([x, y, 0.0]))


def footprint_collides(x: float, y: float, psi: float, length: float, width: float,
                       poses: np.ndarray, dims: np.ndarray) -> bool:
    """Exact check of one footprint against K obstacle boxes (poses (K, 3), dims (K, 2)):
    python-fcl decides every pair whose circumscribed circles intersect."""
    if poses.shape[0] == 0:
        return False
    reach = np.hypot(length, width) / 2 + np.hypot(dims[:, 0], dims[:, 1]) / 2
    near = np.flatnonzero((poses[:, 0] - x) ** 2 + (poses[:, 1] - y) ** 2 <= reach ** 2)
    if near.size == 0:
        return False
    return bool(fcl_overlap(x, y, psi, length, width, poses[near, 0], poses[near, 1],
                            poses[near, 2], dims[near, 0], dims[near, 1]).any())
