import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from l2s.core.geometry import (STAND_TANGENTIAL, GeometryError, arc_polyline, cartesian_to_frenet_state,
                          frenet_to_cartesian_state, reference_path, straight_polyline)


def s_curve():
    a = arc_polyline(40.0, 60.0, step=1.0, left=True)
    end_heading = 60.0 / 40.0
    b = arc_polyline(40.0, 60.0, step=1.0, left=False, origin=a[-1], heading=end_heading)
    return np.vstack([a, b[1:]])


PATHS = {
    "straight": lambda: reference_path(straight_polyline(120.0, step=7.0, heading=0.4)),
    "arc": lambda: reference_path(arc_polyline(30.0, 90.0, step=0.7)),
    "s_curve": lambda: reference_path(s_curve()),
}


@pytest.mark.parametrize("name", PATHS)
def test_round_trip_curvilinear_cartesian(name):
    path = PATHS[name]()
    rng = np.random.default_rng(1)
    s = rng.uniform(0.0, path.length, 2000)
    d = rng.uniform(-4.0, 4.0, 2000)
    x, y = path.to_cartesian(s, d)
    s2, d2 = path.to_curvilinear(x, y)
    assert np.max(np.abs(s2 - s)) < 1e-6
    assert np.max(np.abs(d2 - d)) < 1e-6


@pytest.mark.parametrize("name", PATHS)
def test_round_trip_cartesian_curvilinear(name):
    path = PATHS[name]()
    rng = np.random.default_rng(2)
    s = rng.uniform(0.0, path.length, 500)
    x0, y0 = path.to_cartesian(s, rng.uniform(-3, 3, 500))
    s1, d1 = path.to_curvilinear(x0, y0)
    x1, y1 = path.to_cartesian(s1, d1)
    assert np.max(np.hypot(x1 - x0, y1 - y0)) < 1e-6


def test_geometry_of_known_shapes():
    straight = PATHS["straight"]()
    assert straight.length == pytest.approx(119.0, abs=1e-6)   # 17 steps of 7 m
    assert np.max(np.abs(straight.kappa)) < 1e-9
    assert np.allclose(straight.theta, 0.4)
    arc = PATHS["arc"]()
    inner = (arc.s > 10) & (arc.s < arc.length - 10)
    assert np.allclose(arc.kappa[inner], 1 / 30.0, rtol=0.02)


def test_arc_length_is_metric():
    path = PATHS["s_curve"]()
    seg = np.hypot(np.diff(path.x), np.diff(path.y))
    assert np.allclose(seg, path.ds, rtol=1e-3)


@pytest.mark.parametrize("points, reason", [
    ([[0.0, 0.0]], "two distinct"),
    ([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]], "two distinct"),
    ([[0.0, 0.0], [np.nan, 1.0], [2.0, 0.0]], "NaN"),
    ([[0.0, 0.0], [np.inf, 1.0]], "NaN"),
    ([1.0, 2.0, 3.0], "shape"),
])
def test_degenerate_paths_are_rejected(points, reason):
    with pytest.raises(GeometryError, match=reason):
        reference_path(points)


def test_to_curvilinear_rejects_nan():
    path = PATHS["straight"]()
    with pytest.raises(GeometryError, match="finite"):
        path.to_curvilinear(np.array([np.nan]), np.array([0.0]))


def test_domain_membership():
    path = PATHS["arc"]()   # kappa = 1/30: normals cross at d = 30
    s = np.array([10.0, 10.0, 10.0, -100.0, path.length + 100.0])
    d = np.array([0.0, 9.0, -9.0, 0.0, 0.0])
    assert path.in_domain(s, d).tolist() == [True, True, True, False, False]
    tight = reference_path(arc_polyline(5.0, 10.0, step=0.2), half_width=10.0)
    assert not tight.in_domain(np.array([5.0]), np.array([4.8]))[0]   # 1 - d/R < 0.1


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 80), st.floats(0, 20), st.floats(-3, 3), st.floats(-3, 3),
       st.floats(-2, 2), st.floats(-2, 2))
def test_frenet_cartesian_state_inverse(s, s_dot, s_ddot, d, d_dot, d_ddot):
    path = PATHS["s_curve"]()
    c = frenet_to_cartesian_state(path, s, s_dot, s_ddot, d, d_dot, d_ddot)
    if s_dot * c["one_m_kd"] <= STAND_TANGENTIAL:     # standing: the heading is Gamma's
        assert c["cos_rel"] == 1.0 and c["sin_rel"] == 0.0
        return
    if c["v"] < 1e-2:
        return
    back = cartesian_to_frenet_state(path, c["x"], c["y"], c["psi"], c["v"], c["a_lon"],
                                     c["kappa"])
    assert np.allclose(back, (s, s_dot, s_ddot, d, d_dot, d_ddot), atol=1e-6)
