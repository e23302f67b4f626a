import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from l2s.core.geometry import reference_path, straight_polyline
from l2s.planner.generation import (evaluate_polynomials, quartic_coefficients,
                                         quintic_coefficients, squared_jerk_integrals,
                                         time_grid, trajectory)


def _poly(c, t, k=0):
    p = np.polynomial.polynomial.Polynomial(c)
    return p.deriv(k)(t) if k else p(t)


@settings(max_examples=300, deadline=None)
@given(st.floats(-50, 50), st.floats(0, 20), st.floats(-8, 8), st.floats(0, 15),
       st.floats(0.3, 1.5))
def test_quartic_boundary_conditions(s0, v0, a0, v1, tau):
    c = quartic_coefficients(s0, v0, a0, v1, tau)
    assert abs(_poly(c, 0.0) - s0) < 1e-9
    assert abs(_poly(c, 0.0, 1) - v0) < 1e-9
    assert abs(_poly(c, 0.0, 2) - a0) < 1e-9
    assert abs(_poly(c, tau, 1) - v1) < 1e-9
    assert abs(_poly(c, tau, 2)) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.floats(-5, 5), st.floats(-4, 4), st.floats(-6, 6), st.floats(-5, 5),
       st.floats(0.3, 1.5))
def test_quintic_boundary_conditions(d0, dv0, da0, d1, tau):
    c = quintic_coefficients(d0, dv0, da0, d1, tau)
    assert abs(_poly(c, 0.0) - d0) < 1e-9
    assert abs(_poly(c, 0.0, 1) - dv0) < 1e-9
    assert abs(_poly(c, 0.0, 2) - da0) < 1e-9
    assert abs(_poly(c, tau) - d1) < 1e-9
    assert abs(_poly(c, tau, 1)) < 1e-9
    assert abs(_poly(c, tau, 2)) < 1e-9


def test_squared_jerk_matches_quadrature():
    c = quartic_coefficients(0.0, 8.0, 1.0, 12.0, 1.1)
    q = quintic_coefficients(0.3, 0.5, -0.4, 2.5, 1.1)
    lon, lat = squared_jerk_integrals(c[3], c[4], q[3], q[4], q[5], 1.1)
    t = np.linspace(0, 1.1, 20001)
    assert lon == pytest.approx(np.trapezoid(_poly(c, t, 3) ** 2, t), rel=1e-6)
    assert lat == pytest.approx(np.trapezoid(_poly(q, t, 3) ** 2, t), rel=1e-6)


def test_extension_after_tau_is_constant_speed_and_offset():
    c = quartic_coefficients(0.0, 5.0, 0.0, 9.0, 0.8)
    q = quintic_coefficients(0.0, 0.0, 0.0, 2.0, 0.8)
    at_tau = evaluate_polynomials(*c, *q, 9.0, 0.8, 0.8)
    later = evaluate_polynomials(*c, *q, 9.0, 0.8, 2.3)
    assert later[0] == pytest.approx(at_tau[0] + 9.0 * 1.5)
    assert later[1:] == pytest.approx((9.0, 0.0, 2.0, 0.0, 0.0), abs=1e-12)


def test_trajectory_on_straight_path_is_consistent():
    path = reference_path(straight_polyline(100.0))
    t = time_grid(3.0, 0.1)
    tr = trajectory(path, (5.0, 10.0, 0.0, 0.0, 0.0, 0.0), (0.0, 10.0, 1.0), t)
    assert t.shape == (31,)
    assert np.allclose(tr["x"], 5.0 + 10.0 * t)
    assert np.allclose(tr["y"], 0.0)
    assert np.allclose(tr["v"], 10.0)
    assert np.allclose(tr["kappa"], 0.0)


def test_time_grid_validation():
    with pytest.raises(ValueError, match="multiple"):
        time_grid(3.05, 0.1)
    with pytest.raises(ValueError):
        time_grid(3.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 20.0), st.floats(-1.5, 1.5), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0),
       st.floats(0.0, 20.0), st.floats(0.3, 1.5))
def test_trajectory_kernel_is_the_frenet_series_through_frenet_point(v0, d0, dv0, d1, v1, tau):
    """`trajectory`'s one compiled pass gives what the Frenet series through the vectorised
    `frenet_to_cartesian_state` gives, with psi unwrapped (np.unwrap), on a curving road."""
    from l2s.core.geometry import frenet_to_cartesian_state

    theta = np.linspace(0.0, 2.5, 200)
    path = reference_path(np.stack([40.0 * np.sin(theta), 40.0 * (1.0 - np.cos(theta))], 1))
    t = time_grid(3.0, 0.1)
    ego, goal = (5.0, v0, 0.0, d0, dv0, 0.0), (d1, v1, tau)
    tr = trajectory(path, ego, goal, t)
    c = np.array(quartic_coefficients(ego[0], ego[1], ego[2], v1, tau))
    q = np.array(quintic_coefficients(ego[3], ego[4], ego[5], d1, tau))
    series = np.array([evaluate_polynomials(*c, *q, v1, tau, tj) for tj in t]).T
    ref = frenet_to_cartesian_state(path, *series)
    for name, want in (("s", series[0]), ("s_dot", series[1]), ("d", series[3]),
                       ("x", ref["x"]), ("y", ref["y"]), ("v", ref["v"]), ("a", ref["a_lon"]),
                       ("a_lat", ref["a_lat"]), ("kappa", ref["kappa"]),
                       ("yaw_rate", ref["yaw_rate"]), ("psi", np.unwrap(ref["psi"]))):
        assert np.allclose(tr[name], want, rtol=0, atol=1e-9), name
    assert np.array_equal(tr["t"], t)
