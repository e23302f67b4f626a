"""The KS executor: CommonRoad's kinematic single-track model, judged by CommonRoad's own code."""
import math
import warnings

import numpy as np
import pytest

from l2s.sim import ks_model

DT = 0.1


def plan_from_curvature(kappa, v: float, psi0: float = 0.0) -> dict:
    """A rear-axle plan (what the planner hands the executor) driving curvature profile
    `kappa` (held over each 0.1 s step) at constant speed v from the origin, integrated
    exactly (arcs) so that the plan itself is a true path."""
    kappa = np.asarray(kappa, float)
    n = kappa.shape[0]
    x, y, psi = np.zeros(n), np.zeros(n), np.full(n, psi0)
    for k in range(1, n):
        dpsi = v * kappa[k - 1] * DT
        chord = v * DT * (np.sinc(dpsi / (2 * np.pi)) if dpsi else 1.0)
        mid = psi[k - 1] + 0.5 * dpsi
        x[k], y[k] = x[k - 1] + chord * np.cos(mid), y[k - 1] + chord * np.sin(mid)
        psi[k] = psi[k - 1] + dpsi
    return {"t": np.arange(n) * DT, "x": x, "y": y, "psi": psi, "v": np.full(n, v),
            "a": np.zeros(n), "kappa": kappa}


def start_state(plan: dict, delta: float) -> dict:
    """The centre state whose rear axle stands at the plan's start."""
    b = ks_model.bmw_320i().b
    psi = plan["psi"][0]
    return ks_model.initial_state(plan["x"][0] + b * math.cos(psi),
                                  plan["y"][0] + b * math.sin(psi), psi, plan["v"][0],
                                  delta=delta)


def test_a_constant_curvature_plan_is_followed_closely():
    p = ks_model.bmw_320i()
    kappa = 1.0 / 40.0
    plan = plan_from_curvature(np.full(31, kappa), 10.0)
    state = start_state(plan, math.atan((p.a + p.b) * kappa))
    rows = ks_model.track_ks(state, plan, 30, DT)
    for k, row in enumerate(rows, start=1):
        xr, yr = ks_model.rear_axle(row)
        assert math.hypot(xr - plan["x"][k], yr - plan["y"][k]) < 0.01
        assert abs(row["psi"] - plan["psi"][k]) < 0.002
        assert row["kappa"] == pytest.approx(kappa, rel=0.05)


def test_the_steering_rate_never_exceeds_the_vehicle_limit():
    # straight, then a sudden 12 m radius turn the steering cannot reach at once
    kappa = np.concatenate([np.zeros(8), np.full(23, 1.0 / 12.0)])
    plan = plan_from_curvature(kappa, 6.0)
    rows = ks_model.track_ks(start_state(plan, 0.0), plan, 30, DT)
    delta = np.array([0.0] + [r["delta"] for r in rows])
    rate = np.abs(np.diff(delta)) / DT
    assert rate.max() <= ks_model.bmw_320i().steering.v_max + 1e-9
    assert rate.max() > 0.39                 # it did need the whole limit
    # the preview starts steering before the plan's curvature jumps
    assert abs(delta[8]) > 0.05


def test_one_ks_step_matches_the_solution_checkers_own_simulation():
    from commonroad.common.solution import VehicleModel, VehicleType
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    dyn = VehicleDynamics.from_model(VehicleModel.KS, VehicleType.BMW_320i)
    for x0, u in [((1.0, 2.0, 0.1, 12.0, 0.3), (0.4, -3.0)),
                  ((0.0, 0.0, -0.5, 3.0, -1.0), (-0.2, 2.0)),
                  ((5.0, -1.0, 0.02, 9.0, 2.0), (0.0, 8.0))]:      # above v_switch: capped
        ours = ks_model.ks_step(np.array(x0), u, DT)
        theirs = dyn.forward_simulation(np.array(x0), np.array(u), DT, throw=True)
        assert np.allclose(ours, theirs, atol=1e-6)


def test_clipped_inputs_respect_bounds_friction_and_no_reversing():
    p = ks_model.bmw_320i()
    lo = p.longitudinal
    # fast and steered: the friction circle leaves little room for the pedal
    x = np.array([0.0, 0.0, 0.15, 14.0, 0.0])
    rate, acc = ks_model.clip_inputs(x, 3.0, 20.0, DT)
    lateral = 14.0 ** 2 * math.tan(0.15) / (p.a + p.b)
    assert abs(rate) <= p.steering.v_max
    assert acc <= lo.a_max * lo.v_switch / 14.0 + 1e-12
    assert acc ** 2 + lateral ** 2 <= lo.a_max ** 2
    # ... and the steering may not go further in: the step would end beyond the circle
    assert 0.15 + rate * DT <= ks_model.steering_angle_cap(14.0 + acc * DT) + 1e-12
    # slow and straight: the steering may turn at its full rate
    rate, _ = ks_model.clip_inputs(np.array([0.0, 0.0, 0.0, 5.0, 0.0]), 3.0, 0.0, DT)
    assert rate == p.steering.v_max
    # nearly stopped: braking never drives the speed below zero within the step
    _, acc = ks_model.clip_inputs(np.array([0.0, 0.0, 0.0, 0.3, 0.0]), 0.0, -11.0, DT)
    assert acc == pytest.approx(-3.0)


def test_a_step_never_ends_outside_the_friction_circle():
    """Speeding up in a bend at the steering angle the start speed allows ends the step
    beyond the friction circle, which CommonRoad's checker tests at the next step's start
    (three RLA pool solutions were refused so); the clip steers out or lifts the pedal."""
    from commonroad.common.solution import VehicleModel, VehicleType
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    dyn = VehicleDynamics.from_model(VehicleModel.KS, VehicleType.BMW_320i)
    cap = ks_model.steering_angle_cap
    cases = [(-0.437, 7.7, 0.0, 3.0),                  # holds the angle and speeds up
             (cap(7.0), 7.0, 0.4, 3.0),                # steers in at the cap and speeds up
             (-cap(12.0), 12.0, -0.4, 0.5)]            # at the cap at speed
    for delta, v, rate, acc in cases:
        x = np.array([0.0, 0.0, delta, v, 0.3])
        naive = ks_model.ks_step(x, (rate, acc), DT)
        assert dyn.violates_friction_circle(naive, np.array([0.0, 0.0]))   # the case bites
        u = ks_model.clip_inputs(x, rate, acc, DT)
        assert not dyn.violates_friction_circle(x, np.array(u))
        end = ks_model.ks_step(x, u, DT)
        assert not dyn.violates_friction_circle(end, np.array([0.0, 0.0]))
        assert abs(end[2]) <= cap(end[3]) + 1e-9


def test_commonroad_accepts_an_executed_trajectory_as_ks_feasible():
    """CommonRoad's feasibility checker (the one `valid_solution` runs) rebuilds every
    transition of an executed S-curve that keeps the steering at its rate limit."""
    from commonroad.common.solution import VehicleModel, VehicleType
    from commonroad.scenario.state import KSState
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_dc.feasibility.feasibility_checker import trajectory_feasibility
    from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics

    kappa = np.concatenate([np.zeros(5), np.full(10, 1 / 15), np.full(10, -1 / 15),
                            np.zeros(6)])
    plan = plan_from_curvature(kappa, 8.0)
    state = start_state(plan, 0.0)
    rows = [state] + ks_model.track_ks(state, plan, 30, DT)
    states = [KSState(time_step=k, position=np.array([r["x"], r["y"]]),
                      steering_angle=r["delta"], velocity=r["v"], orientation=r["psi"])
              for k, r in enumerate(rows)]
    dyn = VehicleDynamics.from_model(VehicleModel.KS, VehicleType.BMW_320i)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok, inputs = trajectory_feasibility(Trajectory(0, states), dyn, DT)
    assert ok and len(inputs.state_list) == 30
    # and the same trajectory with one state moved 5 cm sideways is refused (the test bites)
    bad = list(states)
    s = bad[12]
    bad[12] = KSState(time_step=s.time_step, position=s.position + np.array([0.0, 0.05]),
                      steering_angle=s.steering_angle, velocity=s.velocity,
                      orientation=s.orientation)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok_bad, _ = trajectory_feasibility(Trajectory(0, bad), dyn, DT)
    assert not ok_bad


def test_the_planning_vehicle_is_the_bmw_320i_with_the_rear_axle_planned():
    p = ks_model.bmw_320i()
    veh = ks_model.ks_vehicle()
    assert (veh.length, veh.width) == (p.l, p.w)
    assert veh.wheelbase == pytest.approx(p.a + p.b)
    assert veh.no_slip_offset == pytest.approx(p.b)
    assert veh.kappa_max == pytest.approx(math.tan(p.steering.max) / (p.a + p.b))
    # a steering-rate-limited curvature rate: steering_rate_max / wheelbase at delta = 0
    assert ks_model.steering_kappa_dot_bound() == pytest.approx(0.4 / (p.a + p.b))


def test_a_corner_cap_is_held_past_the_corner_for_proposals_only():
    from l2s.core.geometry import arc_polyline, reference_path, straight_polyline

    a = straight_polyline(40.0, step=1.0)
    arc = arc_polyline(10.0, 15.0, origin=a[-1])
    b = straight_polyline(40.0, step=1.0, heading=1.5, origin=arc[-1])
    path = reference_path(np.vstack([a, arc[1:], b[1:]]))
    plain = ks_model.corner_speeds(path, ks_model.CORNER_KAPPA_DOT)
    held = ks_model.proposal_speed_caps(path)
    lag = int(math.ceil(ks_model.PROPOSAL_EXIT_HOLD / path.ds))
    expect = [plain[max(0, i - lag):i + 1].min() for i in range(plain.shape[0])]
    assert np.allclose(held, expect)                 # the minimum over the last hold metres
    assert np.any(held < plain - 1.0)                # ... which is lower just past the corner
    assert ks_model.max_proposal_speed(10.0, 4.0) == pytest.approx(
        ks_model.PROPOSAL_SPEED_RATIO * 4.0)
