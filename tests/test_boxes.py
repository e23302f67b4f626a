"""The compiled SAT (used by the planner's screening) against python-fcl, and distances."""
import numpy as np
import pytest
from shapely.geometry import Polygon

from l2s.core.boxes import box_corners, box_distance, fcl_overlap, sat_overlap


def _random_pairs(rng, n):
    ax, ay = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    bx, by = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    apsi, bpsi = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    al, aw = rng.uniform(0.5, 5, n), rng.uniform(0.3, 2.5, n)
    bl, bw = rng.uniform(0.5, 5, n), rng.uniform(0.3, 2.5, n)
    return ax, ay, apsi, al, aw, bx, by, bpsi, bl, bw


def _near_touching_pairs(rng, n, gap):
    """B placed along a random direction exactly `gap` beyond first contact (SAT support
    distance along the centre line is found by bisection on the exact fcl-free geometry)."""
    ax, ay, apsi, al, aw, _, _, bpsi, bl, bw = _random_pairs(rng, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    ux, uy = np.cos(ang), np.sin(ang)
    lo, hi = np.zeros(n), np.full(n, 20.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        hit = sat_overlap(ax, ay, np.cos(apsi), np.sin(apsi), al / 2, aw / 2,
                          ax + mid * ux, ay + mid * uy, np.cos(bpsi), np.sin(bpsi), bl / 2, bw / 2)
        lo, hi = np.where(hit, mid, lo), np.where(hit, hi, mid)
    r = hi + gap
    return ax, ay, apsi, al, aw, ax + r * ux, ay + r * uy, bpsi, bl, bw


def _both(pairs):
    ax, ay, apsi, al, aw, bx, by, bpsi, bl, bw = pairs
    ours = sat_overlap(ax, ay, np.cos(apsi), np.sin(apsi), al / 2, aw / 2,
                       bx, by, np.cos(bpsi), np.sin(bpsi), bl / 2, bw / 2)
    return ours, fcl_overlap(*pairs)


def test_sat_agrees_with_fcl_on_random_pairs():
    rng = np.random.default_rng(0)
    ours, ref = _both(_random_pairs(rng, 8000))
    assert 0.2 < ours.mean() < 0.8            # both outcomes well represented
    assert np.array_equal(ours, ref)


@pytest.mark.parametrize("gap", [1e-6, -1e-6])
def test_sat_agrees_with_fcl_just_apart_and_just_overlapping(gap):
    rng = np.random.default_rng(1 if gap > 0 else 2)
    ours, ref = _both(_near_touching_pairs(rng, 1000, gap))
    assert (ours.all() if gap < 0 else not ours.any()) and np.array_equal(ours, ref)


def test_exact_touching_counts_as_overlap_like_fcl():
    # axis-aligned boxes touching on an edge, a corner, or with a representable offset
    cases = [((0, 0, 0, 4, 2), (4, 0, 0, 4, 2)), ((0, 0, 0, 4, 2), (4, 2, 0, 4, 2)),
             ((0, 0, 0, 4, 2), (0.5, 2, 0, 4, 2)), ((1.25, -0.5, 0, 2.5, 1), (3.5, -0.5, 0, 2, 1)),
             ((0, 0, 0, 4, 2), (4.25, 0, 0, 4, 2))]
    for (a, b) in cases:
        pairs = tuple(np.array([v], float) for v in (*a, *b))
        ours, ref = _both(pairs)
        assert ours[0] == ref[0]
    assert _both(tuple(np.array([v], float) for v in (0, 0, 0, 4, 2, 4, 0, 0, 4, 2)))[0][0]


def test_box_distance_matches_shapely():
    rng = np.random.default_rng(3)
    ax, ay, apsi, al, aw, bx, by, bpsi, bl, bw = _random_pairs(rng, 400)
    bx, by = bx * 3, by * 3
    ours = box_distance(ax, ay, np.cos(apsi), np.sin(apsi), al / 2, aw / 2,
                        bx, by, np.cos(bpsi), np.sin(bpsi), bl / 2, bw / 2)
    ca = box_corners(ax, ay, np.cos(apsi), np.sin(apsi), al / 2, aw / 2)
    cb = box_corners(bx, by, np.cos(bpsi), np.sin(bpsi), bl / 2, bw / 2)
    ref = np.array([Polygon(p).distance(Polygon(q)) for p, q in zip(ca, cb)])
    assert np.allclose(ours, ref, atol=1e-9)
    assert (ours == 0).any() and (ours > 0).any()
