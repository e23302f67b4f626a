import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from l2s.core.action import (ACTION_HIGH, ACTION_LOW, PAPER_DOMAIN, ActionDomain, ActionError,
                             from_unit, to_unit, validate_goal)
from l2s.core.setting import needs_goal
from l2s.planner.config import STEERING_ONLY_REACH, PlannerConfig, ProposalReach
from l2s.planner.sampling import (SettingError, _goals_in, adaptive_start_layer,
                                  candidate_count, distinct_goals, grid_shape,
                                  neighbourhood_offsets, neighbourhood_ring, sample_goals,
                                  uniform_goals, within_reach)

COUNTS = {"B800": 800, "B605": 605, "B236": 236, "B125": 125, "B1": 1, "random": 1,
          "RL": 1, "RL1": 27, "RL2": 125, "RL3": 343}


@pytest.mark.parametrize("setting, n", COUNTS.items())
def test_candidate_counts_are_exact(setting, n):
    goal = (4.9, 14.9, 1.45)   # near the domain corner: clipping must not drop any
    goals = sample_goals(setting, goal if needs_goal(setting) else None,
                         np.random.default_rng(0))
    assert goals.shape == (n, 3)
    assert candidate_count(setting) == n
    assert np.all(goals >= ACTION_LOW - 1e-12) and np.all(goals <= ACTION_HIGH + 1e-12)


def test_grids_where_counts_factor():
    assert grid_shape(800) == (10, 10, 8)
    assert grid_shape(605) == (11, 11, 5)
    assert grid_shape(125) == (5, 5, 5)
    assert grid_shape(236) is None            # 2 * 2 * 59: stratified design instead
    g = uniform_goals(125)
    assert sorted(set(np.round(g[:, 0], 9))) == [-5.0, -2.5, 0.0, 2.5, 5.0]


def test_stratified_design_is_deterministic_and_stratified():
    a, b = uniform_goals(236), _goals_in(236, PAPER_DOMAIN, None)    # cached, fresh
    assert np.array_equal(a, b)
    unit = (a - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW)
    for axis in range(3):   # Latin hypercube: one sample per stratum in every axis
        strata = np.floor(unit[:, axis] * 236).astype(int)
        assert sorted(strata.tolist()) == list(range(236))


def _numpy_grid(shape, dom, speed_anchor):
    """The grid as numpy writes it (linspace, a shift through a value, meshgrid): what the
    compiled `_goals_in` must equal bit for bit."""
    def through(axis, low, high, value):
        if axis.shape[0] < 2 or not low < value < high:
            return axis
        return np.clip(axis + (value - axis[np.argmin(np.abs(axis - value))]), low, high)
    axes = [np.linspace(lo, hi, m) if m > 1 else np.array([(lo + hi) / 2])
            for lo, hi, m in zip(dom.low, dom.high, shape)]
    if not dom.is_paper:
        axes[0] = through(axes[0], dom.low[0], dom.high[0], 0.0)
        if speed_anchor is not None:
            axes[1] = through(axes[1], dom.low[1], dom.high[1], float(speed_anchor))
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


# no deadline where a compiled kernel is called: its first call compiles it wherever numba's
# cache is stale (a changed source, a fresh clone), 0.7 s against hypothesis's 200 ms
@settings(deadline=None)
@given(st.floats(-6.0, 0.0), st.floats(0.0, 6.0), st.floats(0.0, 30.0), st.floats(0.0, 20.0),
       st.floats(0.1, 1.0), st.floats(0.0, 2.0), st.one_of(st.none(), st.floats(-1.0, 45.0)),
       st.sampled_from([800, 605, 125, 27, 8, 1]))
@example(-5e-324, 0.0, 0.0, 0.0, 1.0, 0.0, None, 800)   # a span that underflows the step
def test_a_scene_grid_is_numpys_linspace_meshgrid_bit_for_bit(d_lo, d_hi, v_lo, v_span, t_lo,
                                                              t_span, anchor, n):
    dom = ActionDomain([d_lo, v_lo, t_lo], [d_hi, v_lo + v_span, t_lo + t_span])
    goals = _goals_in(n, dom, anchor)
    assert goals.shape == (n, 3) and not goals.flags.writeable
    assert np.array_equal(goals, _numpy_grid(grid_shape(n), dom, anchor))
    assert np.array_equal(uniform_goals(n), _numpy_grid(grid_shape(n), PAPER_DOMAIN, anchor))


def test_neighbourhood_layers_grow_and_keep_goal_first():
    off = neighbourhood_offsets(3)
    assert off.shape == (343, 3) and np.all(off[0] == 0)
    d_levels = np.unique(np.abs(off[:, 0]))
    steps = np.diff(d_levels)
    assert np.all(steps[1:] > steps[:-1])          # offsets grow with each layer
    g = np.array([0.0, 7.0, 0.9])
    goals = sample_goals("RL2", g)
    assert np.allclose(goals[0], g)


@pytest.mark.parametrize("spread", [1.0, 2.0, 2.5])
def test_a_speed_spread_widens_only_a_fixed_neighbourhoods_speed_offsets(spread):
    paper, spread_off = neighbourhood_offsets(2), neighbourhood_offsets(2, spread)
    assert spread_off.shape == (125, 3) and np.all(spread_off[0] == 0)
    assert np.array_equal(spread_off[:, [0, 2]], paper[:, [0, 2]])
    assert np.allclose(spread_off[:, 1], spread * paper[:, 1])
    assert sorted(set(np.round(spread_off[:, 1], 9))) == pytest.approx(
        [-2.25 * spread, -0.75 * spread, 0.0, 0.75 * spread, 2.25 * spread])
    g = np.array([0.0, 7.0, 0.9])
    assert np.allclose(sample_goals("RL2", g, speed_spread=spread), g + spread_off)
    # the adaptive setting's rings 0..3 keep the paper's offsets: RL3's set, each goal once
    rings = np.concatenate([neighbourhood_ring(j) for j in range(4)])
    assert rings.shape == (343, 3)
    assert sorted(map(tuple, np.round(rings, 9))) == sorted(
        map(tuple, np.round(neighbourhood_offsets(3), 9)))
    assert np.array_equal(sample_goals("RLA", g, speed_spread=spread), sample_goals("RLA", g))


def test_random_setting_uses_the_generator():
    a = sample_goals("random", rng=np.random.default_rng(5))
    b = sample_goals("random", rng=np.random.default_rng(5))
    c = sample_goals("random", rng=np.random.default_rng(6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("name", ["B0", "B-3", "RLx", "b800", "", "RL99", "uniform"])
def test_unknown_settings_are_rejected(name):
    with pytest.raises(SettingError, match="setting"):
        sample_goals(name, (0, 5, 1))


def test_rl_needs_a_goal():
    with pytest.raises(SettingError, match="needs a goal"):
        sample_goals("RL1")


@pytest.mark.parametrize("goal, field", [((7.0, 5.0, 1.0), "goal.d"), ((0.0, -1.0, 1.0), "goal.s_dot"),
                                         ((0.0, 5.0, 2.0), "goal.tau"), ((0.0, np.nan, 1.0), "goal.s_dot"),
                                         ((0.0, 5.0), "shape")])
def test_goal_outside_domain_names_the_field(goal, field):
    with pytest.raises(ActionError, match=field):
        validate_goal(goal)


def test_unit_mapping_round_trip():
    g = np.array([1.5, 3.0, 0.7])
    assert np.allclose(from_unit(to_unit(g)), g)
    assert np.allclose(from_unit([-1, -1, -1]), ACTION_LOW)
    assert np.allclose(from_unit([1, 1, 1]), ACTION_HIGH)


def test_a_scenario_speed_bound_clamps_only_the_proposals_speed():
    from l2s.planner.sampling import clamp_proposal_speed

    g = clamp_proposal_speed([1.0, 12.0, 1.2], 4.5)
    assert g.tolist() == [1.0, 4.5, 1.2]
    assert clamp_proposal_speed([1.0, 3.0, 1.2], 4.5).tolist() == [1.0, 3.0, 1.2]
    assert clamp_proposal_speed([1.0, 3.0, 1.2], -2.0)[1] == 0.0     # never below the domain
    with pytest.raises(ValueError, match="s_dot"):
        clamp_proposal_speed([1.0, 99.0, 1.2], 4.5)                  # still validated first


DOMAIN_WIDE = ActionDomain([-5.0, 0.0, 0.3], [5.0, 2000.0, 1.5])   # no speed is clipped


@given(v=st.floats(0.0, 40.0), desired=st.floats(0.0, 45.0), tau=st.floats(0.3, 1.5),
       below=st.floats(0.0, 20.0), top=st.integers(1, 5))
def test_an_adaptive_start_widens_exactly_for_a_proposal_below_what_it_could_ask(
        v, desired, tau, below, top):
    """A proposal `below` m/s under the fastest it could ask for (the desired speed, or the
    top of its reach if lower) starts alone within the margin and at the reach's layer
    (never beyond the setting's last) beyond it; a faster one never starts wider; a lower
    ceiling (a corner's bound) counts as what it could ask for; no reach: always alone."""
    reach = ProposalReach()
    top_of_reach = within_reach([0.0, 1e3, tau], 0.0, v, reach, DOMAIN_WIDE)[1]
    wanted = min(desired, top_of_reach)
    layer = adaptive_start_layer([0.0, wanted - below, tau], v, desired, reach, top)
    if below <= reach.adaptive_slow_margin - 1e-9:
        assert layer == 0
    elif below >= reach.adaptive_slow_margin + 1e-9:
        assert layer == min(reach.adaptive_slow_layer, top)
    faster = adaptive_start_layer([0.0, wanted - below / 2, tau], v, desired, reach, top)
    assert faster <= layer
    capped = adaptive_start_layer([0.0, wanted - below, tau], v, desired, reach, top,
                                  ceiling=wanted - below)
    assert capped == 0
    assert adaptive_start_layer([0.0, wanted - below, tau], v, desired, None, top) == 0


@settings(deadline=None)                   # compiled: see the grid's test above
@given(st.lists(st.tuples(*[st.sampled_from([-0.0, 0.0, 0.3, 1.5, 14.9, np.nan])] * 3),
                min_size=1, max_size=60))
def test_distinct_goals_finds_every_repeat_and_keeps_first_occurrences(rows):
    """Against a plain dictionary over the rows' bytes: the same first occurrences in order
    and the same row -> distinct-row map (bit patterns: -0.0 and 0.0 differ, a NaN equals
    the same NaN)."""
    goals = np.array(rows, dtype=float)
    seen, first, rows_of = {}, [], []
    for i, row in enumerate(goals):
        key = row.tobytes()
        if key not in seen:
            seen[key] = len(first)
            first.append(i)
        rows_of.append(seen[key])
    got = distinct_goals(goals)
    if len(first) == len(goals):
        assert got is None
    else:
        assert got[0].tolist() == first and got[1].tolist() == rows_of
        assert np.array_equal(goals[got[0]][got[1]], goals, equal_nan=True)


def test_a_neighbourhood_at_the_domain_edge_repeats_goals_a_grid_does_not():
    rl2 = sample_goals("RL2", (0.0, 0.2, 1.45))           # slow and long: speeds, taus clip
    first, rows = distinct_goals(rl2)
    assert len(first) < 125 and rows.shape == (125,)
    assert distinct_goals(uniform_goals(800)) is None
    with pytest.raises(ValueError, match="shape"):
        distinct_goals(np.zeros((4, 2)))


def test_the_synthetic_reach_moves_only_an_offset_the_steering_rate_cannot_make():
    """Every synthetic run's default reach: no speed or offset window, only the steering
    bound. A swerve of 4 m in 0.6 s at 10 m/s is cut to what 0.8 of the curvature-rate
    limit allows; its speed, however far from the car's, stays the agent's; a gentle swerve
    is kept as it is. The CommonRoad reach would also have cut the speed and the offset."""
    assert PlannerConfig().proposal_reach == STEERING_ONLY_REACH
    kd = 1.0
    sharp = within_reach([4.0, 15.0, 0.6], 0.0, 10.0, STEERING_ONLY_REACH, kappa_dot_max=kd)
    assert sharp[1] == 15.0 and sharp[2] == 0.6 and 0.0 < sharp[0] < 4.0
    # the kept offset's end jerk 60 d / tau^3 is 0.8 kd v^2 at the start (v0 = 10 m/s)
    assert 60.0 * sharp[0] / 0.6 ** 3 == pytest.approx(0.8 * kd * 10.0 ** 2)
    gentle = within_reach([0.3, 10.0, 1.5], 0.0, 10.0, STEERING_ONLY_REACH, kappa_dot_max=kd)
    assert gentle.tolist() == [0.3, 10.0, 1.5]
    windows = within_reach([1.0, 3.0, 1.5], 0.0, 10.0, ProposalReach(), kappa_dot_max=kd)
    assert windows[1] > 3.0 and windows[0] < 1.0
    with pytest.raises(ValueError, match="proposal_reach.windows"):
        ProposalReach(windows="no")


def test_a_scene_grid_spans_tau_to_the_horizon_and_the_papers_domain_does_not():
    """`reachable_speeds` with a `tau_max`: a scene's domain reaches the asked tau (its d and
    speed bounds untouched where the car can reach them all); the paper's domain, None and a
    domain already that long are returned as they are."""
    from l2s.planner.sampling import reachable_speeds

    a_max, v_switch = 11.5, 7.319          # 10 m/s: the whole 0-20 m/s within reach
    scene = ActionDomain([-2.0, 0.0, 0.3], [1.5, 20.0, 1.5])
    longer = reachable_speeds(scene, 10.0, a_max, v_switch, 3.0)
    assert list(longer.low) == list(scene.low)
    assert list(longer.high) == [1.5, 20.0, 3.0] and list(scene.high) == [1.5, 20.0, 1.5]
    assert reachable_speeds(PAPER_DOMAIN, 10.0, a_max, v_switch, 3.0) is PAPER_DOMAIN
    assert reachable_speeds(scene, 10.0, a_max, v_switch, None) is scene
    assert reachable_speeds(longer, 10.0, a_max, v_switch, 2.0) is longer


def test_only_a_uniform_grid_in_a_scenes_domain_gets_the_longer_taus():
    """B800 in a scene's domain under a config with scene_grid_tau_max samples taus up to it
    (still 800 goals); the same grid in the paper's domain, and an RL neighbourhood (the
    agent's own domain), keep the paper's 1.5 s; without the setting nothing changes."""
    from dataclasses import replace

    from l2s.planner.planner import Planner
    from l2s.planner.scenes import BENCH_GOAL, scene

    problem = scene("straight4")
    scene_dom = ActionDomain([-1.5, 0.0, 0.3], [1.5, 15.0, 1.5])
    here = replace(problem, domain=scene_dom)
    longer = Planner(PlannerConfig(scene_grid_tau_max=3.0))
    for planner, prob, top in ((longer, here, 3.0), (longer, problem, 1.5),
                               (Planner(), here, 1.5)):
        res = planner.plan(prob, "B800")
        assert res.goals.shape == (800, 3)
        assert res.goals[:, 2].max() == pytest.approx(top) and res.goals[:, 2].min() == 0.3
    rl = longer.plan(here, "RL2", BENCH_GOAL)        # the paper-domain proposal, mapped
    assert rl.goals[:, 2].max() <= 1.5 + 1e-9


@pytest.mark.parametrize("bad", [0.0, -1.0, 3.5, float("nan"), "3", True])
def test_a_bad_scene_grid_tau_names_the_field(bad):
    with pytest.raises(ValueError, match="scene_grid_tau_max"):
        PlannerConfig(scene_grid_tau_max=bad)


def test_a_commonroad_run_plans_its_grids_to_the_horizon():
    from l2s.sim.ks_model import planning_config

    assert planning_config(PlannerConfig()).scene_grid_tau_max == 3.0
    assert planning_config(PlannerConfig(scene_grid_tau_max=1.5)).scene_grid_tau_max == 1.5
    assert PlannerConfig().scene_grid_tau_max is None
    assert PlannerConfig.from_dict(PlannerConfig(scene_grid_tau_max=2.0).to_dict()) \
        == PlannerConfig(scene_grid_tau_max=2.0)
