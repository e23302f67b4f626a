"""Seeded, deterministic evasive-scenario generator and the named suites.

`(suite, n, seed)` always yields the same scenarios: scenario i of a suite is drawn from
`numpy.random.default_rng([SUITE_ID[suite], seed, i])`, so `train`, `val` and `test` use
disjoint seed streams and any scenario can be regenerated alone.

Each scenario: a straight, arc or S-curve road with 1 lane (7.4-8.0 m wide: a one-way
street with room beside parked cars) or 2 lanes (3.5 m), Gamma along the ego's start lane that may change to the goal lane, and 1-4
vehicles: the first always blocks Gamma (parked/broken down or crawling), others block it
further ahead or drive in the other lane. The ego must deviate from Gamma to pass.

Solvability rule (checked at construction, never by running a planner):
  R1  every blocking vehicle starts >= 30 m ahead of the ego, consecutive blocking vehicles
      are >= 30 m apart, none stands within 15 m of where Gamma changes lanes, and no
      vehicle is faster than 0.8 x the ego's start speed;
  R2  at every 0.5 s until the time limit, a corridor of width >= ego width + 2 x 0.3 m runs
      continuously along Gamma from the ego's start to the end of the goal region, inside
      the drivable area and outside every vehicle footprint (footprints in Gamma's frame, their
      s-extent widened by 0.3 m and by the distance they move in 0.25 s so the check covers
      the steps between); `corridor_exists` checks it on the finished scenario;
  R3  the time limit allows the distance at 60 % of the desired speed plus 8 s;
  R4  no vehicle's footprint enters the goal region (its s-range in the goal lane) before
      the time limit.
A draw that breaks a rule is redrawn from the same stream (geometry only), so the suites are
not filtered by any planner's result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from l2s.core.geometry import poses_along
from l2s.core.vehicle import Vehicle
from l2s.sim.roads import Road, lanes_of, make_road, offset_profile
from l2s.sim.scenario import EgoStart, Goal, Obstacle, Scenario, gamma_path

SUITE_ID = {"train": 1, "val": 2, "test": 3}
CAR = (4.5, 1.8)
MARGIN = 0.3
CHECK_DT = 0.5
MAX_ATTEMPTS = 200
START_S = 5.0            # m; the ego starts 5 m into the road
GOAL_LENGTH = 20.0       # m of the goal region along its lane
ROAD_PAST_GOAL = 60.0    # m the road runs on past the goal
TRAJECTORY_TAIL = 3.0    # s obstacle trajectories run past the time limit (the default horizon)


def generate_suite(suite: str, n: int, seed: int) -> list[Scenario]:
    if suite not in SUITE_ID:
        raise ValueError(f"unknown suite {suite!r}; choose one of {', '.join(SUITE_ID)}")
    if n < 1 or n > 100000:
        raise ValueError(f"n must be in [1, 100000], got {n}")
    return [generate_scenario(suite, seed, i) for i in range(n)]


def scenario_name(suite: str, seed: int, index: int) -> str:
    """The name of a generated scenario, as runs, results and exports show it."""
    return f"{suite}-{seed}-{int(index):04d}"


def generate_scenario(suite: str, seed: int, index: int, dt: float = 0.1) -> Scenario:
    if suite not in SUITE_ID:
        raise ValueError(f"unknown suite {suite!r}; choose one of {', '.join(SUITE_ID)}")
    rng = np.random.default_rng([SUITE_ID[suite], int(seed), int(index)])
    name = scenario_name(suite, seed, index)
    for attempt in range(MAX_ATTEMPTS):
        sc = _draw(rng, dt, name, dict(suite=suite, seed=int(seed), index=int(index),
                                       attempts=attempt + 1))
        if sc is not None:
            return sc
    raise RuntimeError(f"{suite}-{seed}-{index}: no solvable draw in {MAX_ATTEMPTS} attempts")


@dataclass(frozen=True)
class Layout:
    """One draw's road and route, before any vehicle: road shape, lanes, speeds, the ego's
    start and goal lanes, Gamma's lane change and the time limit (R3)."""

    kind: str
    n_lanes: int
    lane_width: float
    radius: float
    road: Road
    v0: float
    desired_speed: float
    start_lane: int
    goal_lane: int
    goal_lo: float               # the goal region on the road's base line (arc length)
    goal_hi: float
    lc_start: float              # Gamma's lane change [lc_start, lc_start + lc_len]; 1e9: none
    lc_len: float
    time_limit: float

    def gamma_offset(self, s):
        """Gamma's lateral offset from the road's base line at base arc length s."""
        w = self.lane_width
        return offset_profile(s, self.lc_start, self.lc_start + self.lc_len,
                              self.start_lane * w, self.goal_lane * w)


def _draw_layout(rng: np.random.Generator) -> Layout:
    kind = str(rng.choice(["straight", "arc", "s_curve"], p=[0.4, 0.3, 0.3]))
    n_lanes = int(rng.choice([1, 2], p=[0.35, 0.65]))
    lane_w = 3.5 if n_lanes == 2 else float(rng.uniform(7.4, 8.0))
    radius = float(rng.uniform(120.0, 400.0))
    route_len = float(rng.uniform(110.0, 170.0))          # start to the goal region's end
    road = make_road(kind, route_len + ROAD_PAST_GOAL, n_lanes, lane_w, radius,
                     bool(rng.random() < 0.5))
    v0 = float(rng.uniform(7.0, 12.0))
    v_des = float(rng.uniform(10.0, 14.0))
    k0 = int(rng.integers(n_lanes))
    k1 = int(rng.integers(n_lanes)) if n_lanes == 2 and rng.random() < 0.5 else k0
    goal_hi = START_S + route_len
    goal_lo = goal_hi - GOAL_LENGTH
    # Gamma: start lane, optionally a lane change over 40-60 m somewhere in the middle
    lc_len = float(rng.uniform(40.0, 60.0))
    lc_start = float(rng.uniform(START_S + 20.0, goal_lo - lc_len - 5.0)) if k1 != k0 else 1e9
    time_limit = float(np.ceil((goal_hi - START_S) / (0.6 * v_des) + 8.0))
    return Layout(kind, n_lanes, lane_w, radius, road, v0, v_des, k0, k1, goal_lo, goal_hi,
                  lc_start, lc_len, time_limit)


def _draw_vehicles(rng: np.random.Generator, lay: Layout, ego_width: float) -> list[tuple]:
    """1-4 vehicle specs (s0, offset0, speed, lane change (t_start, duration, offset1) or
    None): the first blocks Gamma, later ones block it further ahead or use the other lane."""
    w, s0 = lay.lane_width, START_S
    n_obs = int(rng.integers(1, 5))
    specs: list[tuple] = []
    block_s = float(rng.uniform(s0 + 30.0, s0 + 55.0))
    lc_start, lc_end = lay.lc_start, lay.lc_start + lay.lc_len
    while len(specs) < n_obs:
        blocking = not specs or lay.n_lanes == 1 or rng.random() < 0.55
        if blocking:
            if lc_start - 15.0 < block_s < lc_end + 15.0:
                block_s = lc_end + 15.0                   # not where Gamma changes lanes
            if block_s > lay.goal_lo - 10.0:
                break
            off = float(lay.gamma_offset(block_s))
            if lay.n_lanes == 1:   # parked at one edge, reaching 0.2-1.2 m into Gamma's path
                side = 1.0 if rng.random() < 0.5 else -1.0
                intrusion = float(rng.uniform(0.2, 1.2))
                off = side * (0.5 * ego_width + 0.5 * CAR[1] - intrusion)
            else:
                lane = int(np.clip(np.round(off / w), 0, lay.n_lanes - 1))
                off = lane * w + float(rng.uniform(-0.4, 0.4))
            v_cap = min(0.5 * lay.v0, (lay.goal_lo - 10.0 - block_s) / lay.time_limit)
            speed = 0.0 if rng.random() < 0.6 or v_cap < 1.0 else float(rng.uniform(1.0, v_cap))
            specs.append((block_s, off, speed, None))
            block_s += float(rng.uniform(30.0, 55.0)) + speed * 8.0
        else:
            other = 1 - int(np.clip(np.round(float(lay.gamma_offset(s0 + 40)) / w), 0, 1))
            s_start = float(rng.uniform(s0 + 15.0, lay.goal_lo))
            speed = float(rng.uniform(0.2, 0.8) * lay.v0)
            lc = None
            if rng.random() < 0.3:   # drifts into the ego's lane ahead (cut-in)
                lc = (float(rng.uniform(1.0, 6.0)), float(rng.uniform(3.0, 5.0)), (1 - other) * w)
            specs.append((s_start, other * w, speed, lc))
    return specs


def _tracks(lay: Layout, specs: list[tuple], dt: float
            ) -> tuple[list[Obstacle], list[np.ndarray], list[np.ndarray]]:
    """Each spec's trajectory until TRAJECTORY_TAIL after the time limit: the obstacles and
    their (s, d) on the road's base line."""
    t = np.arange(int(round((lay.time_limit + TRAJECTORY_TAIL) / dt)) + 1) * dt
    base, length = lay.road.base, lay.road.length
    obstacles, track_s, track_d = [], [], []
    for i, (sb, off, speed, lc) in enumerate(specs):
        s_t = np.minimum(sb + speed * t, length - 1.0)
        d_t = (np.full_like(t, off) if lc is None
               else offset_profile(t, lc[0], lc[0] + lc[1], off, lc[2]))
        poses = poses_along(base, s_t, d_t)
        if lc is not None:
            d_dot = np.gradient(d_t, dt)
            poses[:, 2] += np.arctan2(d_dot, np.maximum(speed, 0.1))
        obstacles.append(Obstacle(id=100 + i, length=CAR[0], width=CAR[1], poses=poses,
                                  speed=np.full_like(t, speed),
                                  kind="static" if speed == 0 else "car"))
        track_s.append(s_t)
        track_d.append(d_t)
    return obstacles, track_s, track_d


def _goal_stays_free(lay: Layout, track_s, track_d, dt: float) -> bool:
    """R4: no vehicle footprint enters the goal region (its s-range in the goal lane) before
    the time limit."""
    n_lim = int(round(lay.time_limit / dt)) + 1
    w, goal_d = lay.lane_width, lay.goal_lane * lay.lane_width
    for s_t, d_t in zip(track_s, track_d):
        in_s = ((s_t[:n_lim] + 0.5 * CAR[0] >= lay.goal_lo)
                & (s_t[:n_lim] - 0.5 * CAR[0] <= lay.goal_hi))
        in_d = np.abs(d_t[:n_lim] - goal_d) < 0.5 * w + 0.5 * CAR[1]
        if np.any(in_s & in_d):
            return False
    return True


def _goal_on_gamma(lay: Layout, path) -> Goal:
    """The goal region in Gamma's own arc length (Gamma starts at the ego, s = 0)."""
    w = lay.lane_width
    ends = lay.road.base.to_cartesian(np.array([lay.goal_lo, lay.goal_hi]),
                                      np.full(2, lay.goal_lane * w))
    g_s, _ = path.to_curvilinear(*ends)
    return Goal(float(g_s[0]), float(g_s[1]), -0.5 * w, 0.5 * w, 0.0, lay.time_limit)


def _draw(rng: np.random.Generator, dt: float, name: str, meta: dict) -> Scenario | None:
    """One draw from the stream; None if it breaks a rule (the caller draws again)."""
    lay = _draw_layout(rng)
    specs = _draw_vehicles(rng, lay, Vehicle().width)
    if not specs or max(sp[2] for sp in specs) > 0.8 * lay.v0:       # R1 speeds
        return None
    obstacles, track_s, track_d = _tracks(lay, specs, dt)
    if not _goal_stays_free(lay, track_s, track_d, dt):
        return None
    s_grid = np.arange(START_S, lay.road.length + 1e-9, 1.0)
    reference = np.column_stack(lay.road.base.to_cartesian(s_grid, lay.gamma_offset(s_grid)))
    path = gamma_path(name, reference)
    ego_pose = poses_along(lay.road.base, np.array([START_S]),
                           np.array([lay.start_lane * lay.lane_width]))[0]
    scenario = Scenario(
        name=name, lanes=lanes_of(lay.road), reference=reference, obstacles=obstacles,
        ego=EgoStart(x=float(ego_pose[0]), y=float(ego_pose[1]), psi=float(ego_pose[2]),
                     v=lay.v0),
        goal=_goal_on_gamma(lay, path), time_limit=lay.time_limit, dt=dt,
        desired_speed=lay.desired_speed,
        meta={"road": lay.kind, "lanes": lay.n_lanes, "lane_width": lay.lane_width,
              "radius": lay.radius, "start_lane": lay.start_lane, "goal_lane": lay.goal_lane,
              "obstacles": len(obstacles), "lane_change": lay.goal_lane != lay.start_lane,
              **meta},
        path=path)
    return scenario if corridor_exists(scenario.prepare()) else None


def corridor_exists(sc: Scenario, margin: float = MARGIN) -> bool:
    """Rule R2 on a prepared scenario, in Gamma's frame: at every CHECK_DT until the time
    limit a corridor >= ego width + 2 margin wide runs from s = 0 to the goal's s_hi."""
    ego_w = Vehicle().width
    every = int(round(CHECK_DT / sc.dt))
    steps = np.arange(0, sc.steps + 1, every)
    s_samples = np.arange(0.0, sc.goal.s_hi + 1e-9, 1.0)
    left, right = sc.road.at(sc.path, s_samples)
    k = len(sc.obstacles)
    obs_s = np.full((k, steps.size), -1e9)
    obs_d = np.zeros((k, steps.size))
    half_s = np.zeros(k)
    for i, ob in enumerate(sc.obstacles):
        p = sc._poses[i, steps]
        pres = sc._present[i, steps]
        s, d = sc.path.to_curvilinear(p[:, 0], p[:, 1])
        obs_s[i] = np.where(pres, s, -1e9)
        obs_d[i] = d
        half_s[i] = 0.5 * ob.length + margin + float(np.max(ob.speed)) * 0.5 * CHECK_DT
    half_d = np.array([0.5 * ob.width for ob in sc.obstacles])
    return bool(_corridor_everywhere(s_samples, obs_s, obs_d, half_s, half_d, right, left,
                                     ego_w + 2 * margin))


@njit(cache=True)
def _corridor_everywhere(s_samples, obs_s, obs_d, half_s, half_d, d_right, d_left, req):
    """R2: for every checked time, a chain of free lateral intervals >= req wide, each
    overlapping the next by >= req, from the first to the last s sample. d_right/d_left are
    the road bounds at each s sample; half_s/half_d each obstacle's half extents."""
    n_obs, n_t = obs_s.shape
    n_s = s_samples.shape[0]
    lo = np.empty(n_obs + 1)
    hi = np.empty(n_obs + 1)
    prev_lo = np.empty(n_obs + 1)
    prev_hi = np.empty(n_obs + 1)
    for j in range(n_t):
        n_prev = 0
        for i in range(n_s):
            s = s_samples[i]
            # blocked lateral intervals at this s, sorted by lower end
            blo = np.empty(n_obs)
            bhi = np.empty(n_obs)
            nb = 0
            for k in range(n_obs):
                if abs(s - obs_s[k, j]) <= half_s[k]:
                    blo[nb] = obs_d[k, j] - half_d[k]
                    bhi[nb] = obs_d[k, j] + half_d[k]
                    nb += 1
            order = np.argsort(blo[:nb])
            n_free = 0
            cur = d_right[i]
            for m in range(nb):
                a, b = blo[order[m]], bhi[order[m]]
                if a - cur >= req:
                    lo[n_free] = cur
                    hi[n_free] = a
                    n_free += 1
                cur = max(cur, b)
            if d_left[i] - cur >= req:
                lo[n_free] = cur
                hi[n_free] = d_left[i]
                n_free += 1
            # keep only intervals reachable from the previous sample
            n_keep = 0
            for m in range(n_free):
                reach = i == 0
                for p in range(n_prev):
                    if min(hi[m], prev_hi[p]) - max(lo[m], prev_lo[p]) >= req:
                        reach = True
                        break
                if reach:
                    lo[n_keep] = lo[m]
                    hi[n_keep] = hi[m]
                    n_keep += 1
            if n_keep == 0:
                return False
            for m in range(n_keep):
                prev_lo[m] = lo[m]
                prev_hi[m] = hi[m]
            n_prev = n_keep
    return True
