"""Goal samplers named after the paper's settings (parsed by `l2s.core.setting`).

- `B<n>` (B800, B605, B236, B125, B1, any n >= 1): uniform terminal sampling of the whole
  action domain with exactly n goals: a regular grid when n factors into three balanced
  counts (largest/smallest <= 2.5; tau gets the smallest), otherwise a fixed-seed Latin
  hypercube (space-filling and stratified in every axis). Both are deterministic.
- `random`: one goal drawn uniformly from the action domain per cycle (seeded generator).
- `RL`, `RL1`, `RL2`, `RL3` (`RL<k>` in general): the agent's goal g plus a (2k+1)^3 grid
  of offsets around it; layer j's offset is base * j(j+1)/2 per axis, so offsets grow with
  each layer (on CommonRoad runs the fixed neighbourhoods' speed base is spread:
  `neighbourhood_offsets`). Offsets are clipped to the domain, so the count is exact even at
  its edge.

Every sampler takes the cycle's action domain (`l2s.core.action.ActionDomain`; None: the
paper's). In a scenario's own domain a regular grid's d axis has the reference line d = 0 as one of its
points and its s_dot axis the cycle's desired speed (`speed_anchor`), each shifted by at
most half a spacing (`_axis`): a real road's lane centre is where a car
keeps driving, and a grid that straddles it (the paper's 10 points of [-5, 5] have +-0.56 m
nearest) leaves a slow car only lateral moves its steering cannot make; a coarse speed axis
(B125: 5 points of [0, 17.5] m/s) otherwise holds a 7.7 m/s car at 4.4 m/s. The agent's
proposal arrives in the paper's domain and is carried into the cycle's by
`ActionDomain.map_proposal` before its neighbourhood is laid around it.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from scipy.stats import qmc

from l2s.core.action import PAPER_DOMAIN, ActionDomain
from l2s.core.setting import SettingError, parse_setting

NEIGHBOURHOOD_BASE = np.array([0.3, 0.75, 0.1])   # (d m, s_dot m/s, tau s) of layer 1


def candidate_count(name: str) -> int:
    return parse_setting(name).candidates


@lru_cache(maxsize=64)
def grid_shape(n: int) -> tuple[int, int, int] | None:
    """(n_d, n_sdot, n_tau) with n_d*n_sdot*n_tau == n and max/min <= 2.5, else None
    (cached: the search is quadratic in n, 0.3 ms for 800, and a scene's grid is built
    every cycle)."""
    if n == 1:
        return (1, 1, 1)
    best = None
    for a in range(1, n + 1):
        if n % a:
            continue
        for b in range(1, n // a + 1):
            if (n // a) % b:
                continue
            c = n // a // b
            dims = sorted((a, b, c), reverse=True)
            ratio = dims[0] / dims[2]
            if ratio <= 2.5 and (best is None or ratio < best[0]):
                best = (ratio, (dims[0], dims[1], dims[2]))
    return None if best is None else best[1]


def uniform_goals(n: int, domain: ActionDomain | None = None,
                  speed_anchor: float | None = None) -> np.ndarray:
    """n goals (n, 3) covering the action domain, read-only. The paper's grids are cached
    (the same every cycle); a scenario's domain changes every cycle, so its grid is built
    fresh and passes through d = 0 and through `speed_anchor` (if given)."""
    if domain is None or domain.is_paper:
        return _paper_goals(n)
    return _goals_in(n, domain, speed_anchor)


@lru_cache(maxsize=64)
def _paper_goals(n: int) -> np.ndarray:
    return _goals_in(n, PAPER_DOMAIN, None)


def _goals_in(n: int, dom: ActionDomain, speed_anchor: float | None) -> np.ndarray:
    shape = grid_shape(n)
    if shape is not None:
        goals = np.empty((n, 3))
        anchor = np.nan if dom.is_paper or speed_anchor is None else float(speed_anchor)
        _regular_grid(dom.low, dom.high, shape[0], shape[1], shape[2], not dom.is_paper,
                      anchor, goals)
    else:
        goals = dom.low + _latin_hypercube(n) * (dom.high - dom.low)
    goals.setflags(write=False)
    return goals


@njit(cache=True)
def _axis(lo, hi, m, shift_to, out):
    """`np.linspace(lo, hi, m)` (the midpoint for m = 1) into out, operation for operation;
    unless shift_to is NaN, then shifted by at most half a spacing so that one point is
    shift_to (the end point shifted out is clipped back onto its end). Measured against
    keeping both ends (the other end put back): 24 against 25 of a 38-file B800 sample, 22
    against 27 in B125 (docs/commonroad.md, "Operating envelope")."""
    if m == 1:
        out[0] = (lo + hi) / 2
        return
    step = (hi - lo) / (m - 1)
    for i in range(m):
        # NumPy's own branch for a step that underflows (a span of a few subnormals):
        # the fraction times the span
        out[i] = (i / (m - 1)) * (hi - lo) + lo if step == 0.0 else i * step + lo
    out[m - 1] = hi
    if shift_to == shift_to and lo < shift_to < hi:
        best = 0
        for i in range(1, m):
            if abs(out[i] - shift_to) < abs(out[best] - shift_to):
                best = i
        shift = shift_to - out[best]
        for i in range(m):
            out[i] = min(max(out[i] + shift, lo), hi)


@njit(cache=True)
def _regular_grid(low, high, n_d, n_v, n_t, through_zero, anchor, out):
    """The (n_d n_v n_t, 3) grid of `_goals_in`, d slowest and tau fastest (meshgrid's "ij"
    order), its d axis through 0 where `through_zero` and its speed axis through `anchor`
    (NaN: none). Compiled: a scene's grid is new every cycle, and the array expressions
    (three linspaces, two shifts, a meshgrid) cost 0.1-0.2 ms of B800's 2 ms."""
    ad, av, at = np.empty(n_d), np.empty(n_v), np.empty(n_t)
    _axis(low[0], high[0], n_d, 0.0 if through_zero else np.nan, ad)
    _axis(low[1], high[1], n_v, anchor, av)
    _axis(low[2], high[2], n_t, np.nan, at)
    r = 0
    for i in range(n_d):
        for j in range(n_v):
            for k in range(n_t):
                out[r, 0], out[r, 1], out[r, 2] = ad[i], av[j], at[k]
                r += 1


@lru_cache(maxsize=64)
def _latin_hypercube(n: int) -> np.ndarray:
    """The fixed-seed stratified design in the unit cube (n, 3), read-only."""
    unit = qmc.LatinHypercube(d=3, seed=0).random(n)
    unit.setflags(write=False)
    return unit


@lru_cache(maxsize=16)
def neighbourhood_offsets(layers: int, speed_spread: float = 1.0) -> np.ndarray:
    """((2k+1)^3, 3) offsets, the zero offset first; the speed's times `speed_spread`
    (CommonRoad runs: `ProposalReach.speed_spread`)."""
    j = np.arange(1, layers + 1)
    base = NEIGHBOURHOOD_BASE * np.array([1.0, float(speed_spread), 1.0])
    steps = (j * (j + 1) / 2)[:, None] * base                              # (k, 3)
    axes = [np.concatenate([[0.0], -steps[:, a], steps[:, a]]) for a in range(3)]
    off = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    off.setflags(write=False)
    return off


@lru_cache(maxsize=16)
def neighbourhood_ring(layer: int) -> np.ndarray:
    """The offsets that layer `layer` adds to the neighbourhood of layer - 1 (layer 0: the
    zero offset alone); the rings 0..k together are `neighbourhood_offsets(k)`, nested, so the
    adaptive setting evaluates each goal once however far it widens. Always the paper's
    offsets: the rings widen on their own (RLA reaches +-4.5 m/s at its last)."""
    off = neighbourhood_offsets(layer)
    if layer == 0:
        ring = off[:1].copy()
    else:
        inner = (np.arange(1, layer) * np.arange(2, layer + 1) / 2).max(initial=0.0)
        inside = np.all(np.abs(off) <= inner * NEIGHBOURHOOD_BASE + 1e-9, axis=1)
        ring = off[~inside]
    ring.setflags(write=False)
    return ring


def clamp_proposal_speed(goal, max_speed: float, domain: ActionDomain | None = None
                         ) -> np.ndarray:
    """The proposal with its target speed at most `max_speed` (never below the action
    domain's lowest speed): how a scenario's own speed bound (a CommonRoad corner) narrows the
    agent's action domain before the neighbourhood is laid around the proposal."""
    dom = PAPER_DOMAIN if domain is None else domain
    g = dom.validate(goal).copy()
    g[1] = min(g[1], proposal_speed_ceiling(max_speed, dom))
    return g


def proposal_speed_ceiling(max_speed: float | None, domain: ActionDomain | None = None
                           ) -> float:
    """The fastest target speed a proposal may have this cycle: the domain's top, or the
    scene's bound `max_speed` (a CommonRoad corner; None: no bound) where lower, never below
    the domain's lowest speed. What `clamp_proposal_speed` keeps a proposal under, and so
    the most an adaptive start can ask of it (`adaptive_start_layer`)."""
    dom = PAPER_DOMAIN if domain is None else domain
    top = float(dom.high[1])
    return top if max_speed is None else min(top, max(float(max_speed), float(dom.low[1])))


def within_reach(goal, ego_d: float, ego_speed: float, reach, domain: ActionDomain | None = None,
                 *, ego_d_dot: float = 0.0, ego_d_ddot: float = 0.0,
                 kappa_dot_max: float | None = None) -> np.ndarray:
    """The proposal (validated in `domain`) moved to the nearest goal the car can reach from
    its offset `ego_d` and speed `ego_speed` within the proposal's tau
    (`config.ProposalReach`): the target speed into [v - decel tau, v + accel tau], the
    offset into ego_d +- (lateral_min + lateral_rate v tau), each then kept in the domain
    (a reach beyond the domain's edge gives the edge); neither where `reach.windows` is
    False (the synthetic suite's reach). tau stays the agent's. A proposal already within
    reach is returned unchanged.

    With `kappa_dot_max` (the planning vehicle's curvature-rate limit) the offset is also
    kept where the lateral quintic's jerk at both its ends stays within reach.steer_share
    of what that limit allows (`steerable_offsets`). This bound wins where the two
    disagree: it is the car's limit, the first a heuristic. Why: at 1.8 m/s the first
    window still allowed 0.19 m in 1.5 s, whose first step needs 0.71 1/(m s) against the
    limit 0.45; every candidate of RL2's neighbourhood broke it, and 42 of USA_US101-5_2's
    100 RL2 cycles fell back to uniform sampling (docs/commonroad.md, "The proposal within
    the steering rate")."""
    dom = PAPER_DOMAIN if domain is None else domain
    g = dom.validate(goal).copy()
    v, tau = max(float(ego_speed), 0.0), float(g[2])
    if reach.windows:
        low, high = reach_speed_window(v, tau, reach)
        g[1] = min(max(g[1], low), high)
        lateral = reach.lateral_min + reach.lateral_rate * v * tau
        g[0] = min(max(g[0], float(ego_d) - lateral), float(ego_d) + lateral)
    if kappa_dot_max is not None:
        g[1] = min(max(g[1], float(dom.low[1])), float(dom.high[1]))
        lo, hi = steerable_offsets(ego_d, ego_d_dot, ego_d_ddot, v, max(float(g[1]), 0.0), tau,
                                   reach.steer_share * float(kappa_dot_max))
        g[0] = min(max(g[0], lo), hi)
    return dom.clip(g)


def adaptive_start_layer(goal, ego_speed: float, desired_speed: float, reach, top: int,
                         ceiling: float | None = None) -> int:
    """The layer an adaptive setting (widening up to `top`) starts at for a proposal `goal`
    already within reach: `reach.adaptive_slow_layer` (at most `top`) where the proposal's
    target speed lies more than `reach.adaptive_slow_margin` below the fastest it could ask
    for, min(desired, v + accel tau, `ceiling`) (`ceiling`: `proposal_speed_ceiling`, what
    the proposal was kept under); else 0, the proposal alone. Why: an agent that
    under-speeds gets a neighbourhood with faster goals in it, and the cost, which weighs the
    desired speed, picks among them; a proposal at the speed it could ask for still drives
    alone (`config.ProposalReach`)."""
    if reach is None:
        return 0
    wanted = min(float(desired_speed), reach_speed_window(ego_speed, float(goal[2]), reach)[1])
    if ceiling is not None:
        wanted = min(wanted, float(ceiling))
    if wanted - float(goal[1]) > reach.adaptive_slow_margin:
        return min(int(reach.adaptive_slow_layer), int(top))
    return 0


def reach_speed_window(ego_speed: float, tau: float, reach) -> tuple[float, float]:
    """The target speeds a proposal of horizon `tau` may ask for from `ego_speed`:
    [v - decel tau, v + accel tau] (`config.ProposalReach`; a negative speed counts as 0)."""
    v = max(float(ego_speed), 0.0)
    return v - reach.decel * tau, v + reach.accel * tau


def steerable_offsets(d0: float, d_dot0: float, d_ddot0: float, v0: float, v1: float,
                      tau: float, kappa_dot: float) -> tuple[float, float]:
    """The end offsets d1 whose lateral quintic (from d0, d_dot0, d_ddot0 to rest at d1 in
    tau) keeps its jerk at t = 0 within kappa_dot v0^2 and at t = tau within kappa_dot v1^2:
    on a path of small heading the curvature is about d_ddot / v^2, so its rate is about
    jerk / v^2. Both end jerks are 60 (d1 - d0 - c) / tau^3 with c = 0.6 d_dot0 tau + 0.15
    d_ddot0 tau^2 at the start and 0.4 d_dot0 tau + 0.05 d_ddot0 tau^2 at the end; where the
    two windows do not meet (a fast lateral motion already under way), the one offset that
    balances them (c = 0.5 d_dot0 tau + 0.1 d_ddot0 tau^2)."""
    c0 = 0.6 * d_dot0 * tau + 0.15 * d_ddot0 * tau * tau
    c1 = 0.4 * d_dot0 * tau + 0.05 * d_ddot0 * tau * tau
    w0 = kappa_dot * v0 * v0 * tau ** 3 / 60.0
    w1 = kappa_dot * v1 * v1 * tau ** 3 / 60.0
    lo, hi = max(c0 - w0, c1 - w1), min(c0 + w0, c1 + w1)
    if lo > hi:
        lo = hi = 0.5 * (c0 + c1)
    return float(d0) + lo, float(d0) + hi


REACH_SLACK = 1.1          # the speed window's factor over the car's acceleration limits
REACH_SLACK_SPEED = 0.5    # m/s more at each end


def reachable_speeds(domain: ActionDomain, ego_speed: float, a_max: float, v_switch: float,
                     tau_max: float | None = None) -> ActionDomain:
    """`domain` with its tau range reaching `tau_max` (None: the domain's own) and its s_dot
    range cut to the speeds the car can reach within that longest tau (one domain built, at
    most: a B800 cycle asks for it every time). Why a scene's uniform grid may span tau to
    the horizon (`PlannerConfig.scene_grid_tau_max`): a lateral move within 1.5 s asks more
    curvature rate than the KS car's steering has, one over 3 s does not (RUS_Bicycle-6_2 at
    10 m/s beside a cyclist: 704 of B800's 800 candidates broke a limit at the first cycle,
    447 with the longer taus; docs/commonroad.md, "Operating envelope"). The speeds: a target speed changes by the integral of the acceleration, so a candidate
    whose |a_lon| stays within a_max (and within a_max v_switch / v while it speeds up, a
    bound that falls as v grows: CommonRoad's longitudinal model) changes its speed by at
    most a_max tau_max (drive(v) tau_max up). The quartic's acceleration runs from the start
    value to 0 at tau, which leaves it about a third of that as margin; REACH_SLACK and
    REACH_SLACK_SPEED cover the rest: the target is Gamma's s_dot while the limit is on the
    car's own speed (s_dot (1 - kappa d) and the lateral rate), checked every step. Checked
    rather than proven: on arcs and straights, with lateral speed and start acceleration,
    no goal outside the window passes the car's limits (tests/test_planner.py, hypothesis;
    none of 33,920 outside candidates of 288 recorded pool cycles did). The paper's domain
    is returned as it is. Why: a uniform grid over [0, 41] m/s at 33 m/s put 9 of its 10
    speeds beyond the car's reach (705 of B800's 800 candidates broke a limit on DEU_A9-2)."""
    if domain.is_paper:
        return domain
    v = max(float(ego_speed), 0.0)
    tau = float(domain.high[2]) if tau_max is None else max(float(domain.high[2]),
                                                             float(tau_max))
    drive = a_max if v <= v_switch else a_max * v_switch / v
    v_lo, v_hi = float(domain.low[1]), float(domain.high[1])
    # within the domain; a car above its top gets the top alone
    lo = min(max(v_lo, v - REACH_SLACK * a_max * tau - REACH_SLACK_SPEED), v_hi)
    hi = max(min(v_hi, v + REACH_SLACK * drive * tau + REACH_SLACK_SPEED), lo)
    if lo == v_lo and hi == v_hi and tau == float(domain.high[2]):
        return domain
    low, high = domain.low.copy(), domain.high.copy()
    low[1], high[1], high[2] = lo, hi, tau
    return ActionDomain(low, high)


def sample_goals(name: str, goal=None, rng: np.random.Generator | None = None,
                 domain: ActionDomain | None = None, speed_anchor: float | None = None,
                 speed_spread: float = 1.0) -> np.ndarray:
    """Candidate goals (N, 3) for a setting in `domain` (None: the paper's); RL settings need
    the agent's goal, already in that domain (`ActionDomain.map_proposal`); `speed_anchor`:
    the speed a scenario domain's grid passes through (the cycle's desired speed);
    `speed_spread`: the factor on a fixed neighbourhood's speed offsets (RL<k>; the adaptive
    setting's rings keep the paper's)."""
    dom = PAPER_DOMAIN if domain is None else domain
    setting = parse_setting(name)
    if setting.kind == "uniform":
        return uniform_goals(setting.size, domain, speed_anchor)
    if setting.kind == "random":
        rng = rng if rng is not None else np.random.default_rng(0)
        return (dom.low + rng.random(3) * (dom.high - dom.low))[None, :]
    g = required_proposal(name, goal, domain)
    if setting.kind == "adaptive":      # every goal it may reach, ring by ring (the planner
        # evaluates them one ring at a time: Planner.plan)
        return np.concatenate([adaptive_layer_goals(g, j, domain)
                               for j in range(setting.size + 1)])
    return around(g, neighbourhood_offsets(setting.size, float(speed_spread)), dom)


def around(goal: np.ndarray, offsets: np.ndarray, domain: ActionDomain) -> np.ndarray:
    """`domain.clip(goal + offsets)` in one compiled pass (every RL cycle; the array
    expressions cost 15 us of a 0.5 ms RL2 cycle)."""
    out = np.empty(offsets.shape)
    _around(np.asarray(goal, dtype=float), offsets, domain.low, domain.high, out)
    return out


@njit(cache=True)
def _around(goal, offsets, low, high, out):
    for i in range(offsets.shape[0]):
        for k in range(3):
            out[i, k] = min(max(goal[k] + offsets[i, k], low[k]), high[k])


def distinct_goals(goals) -> tuple[np.ndarray, np.ndarray] | None:
    """None when no two rows of `goals` (N, 3) are equal; else (first, rows): the index of
    each distinct row's first occurrence, in order, and for every row the position of its
    distinct row in `first`. Rows are equal when their floats are bit for bit the same: a
    candidate's trajectory, classes and cost depend on its goal alone (each candidate is
    its own loop iteration in every kernel), so equal goals give equal results, and the
    planner works each one out once. Why: a neighbourhood clipped to the domain's edge
    repeats goals (a fifth of RL2's 125 on real files: a tau at 0.3 or 1.5 s, a speed at 0)."""
    g = np.ascontiguousarray(goals, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3:
        raise ValueError(f"goals must have shape (N, 3), got {g.shape}")
    n = g.shape[0]
    if n < 2:           # RL's proposal, RLA's first layer, the braking answer: every cycle
        return None
    first, rows = np.empty(n, np.int64), np.empty(n, np.int64)
    u = _distinct_rows(g.view(np.uint64), first, rows)
    return None if u == n else (first[:u], rows)


@njit(cache=True)
def _distinct_rows(bits, first, rows):
    """Open addressing over the rows' bit patterns (linear probing, a table at least twice
    the rows): O(N), 10-20 ns a row. The three words are combined and then mixed
    (MurmurHash3's 64-bit finalizer): a grid's floats (-5.0, 3.75, 1.5) have only zeros in
    their low mantissa bits, and a product alone never moves high bits down, so without
    the mixing B605's 605 goals fell into 3 slots (261 us). Returns how many rows are
    distinct."""
    n = bits.shape[0]
    size = 4
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    slots = np.full(size, -1, dtype=np.int64)
    u = 0
    for i in range(n):
        a, b, c = bits[i, 0], bits[i, 1], bits[i, 2]
        h = (a * np.uint64(0x9E3779B97F4A7C15)) ^ (b * np.uint64(0xC2B2AE3D27D4EB4F)) \
            ^ (c * np.uint64(0x165667B19E3779F9))
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xFF51AFD7ED558CCD)
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xC4CEB9FE1A85EC53)
        h ^= h >> np.uint64(33)
        k = np.int64(h & mask)
        while True:
            r = slots[k]
            if r < 0:
                slots[k] = u
                first[u] = i
                rows[i] = u
                u += 1
                break
            f = first[r]
            if bits[f, 0] == a and bits[f, 1] == b and bits[f, 2] == c:
                rows[i] = r
                break
            k = (k + 1) & (size - 1)
    return u


def required_proposal(name: str, goal, domain: ActionDomain | None = None) -> np.ndarray:
    """The agent's goal for a setting that plans around one, validated in `domain`;
    SettingError if absent."""
    if goal is None:
        raise SettingError(f"setting {name!r} needs a goal proposal g = (d, s_dot, tau)")
    return (PAPER_DOMAIN if domain is None else domain).validate(goal)


def adaptive_layer_goals(goal: np.ndarray, layer: int, domain: ActionDomain | None = None
                         ) -> np.ndarray:
    """The goals that widening to `layer` adds around a (validated) proposal."""
    return around(goal, neighbourhood_ring(layer), PAPER_DOMAIN if domain is None else domain)
