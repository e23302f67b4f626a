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

import numpy as np
from numba import njit

from l2s.core.geometry import poses_along
from l2s.core.vehicle import Vehicle
from l2s.sim.roads import lanes_of, make_road, offset_profile
from l2s.sim.scenario import EgoStart, Goal, Obstacle, Scenario

SUITE_ID = {"train": 1, "val": 2, "test": 3}
CAR = (4.5, 1.8)
MARGIN = 0.3
CHECK_DT = 0.5
MAX_ATTEMPTS = 200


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
    for attempt in range(MAX_ATTEMPTS):
        sc = _draw(rng, dt)
        if sc is not None:
            sc.name = scenario_name(suite, seed, index)
            sc.meta.update(suite=suite, seed=int(seed), index=int(index), attempts=attempt + 1)
            return sc
    raise RuntimeError(f"{suite}-{seed}-{index}: no solvable draw in {MAX_ATTEMPTS} attempts")


def _draw(rng: np.random.Generator, dt: float) -> Scenario | None:
    ego_vehicle = Vehicle()
    kind = rng.choice(["straight", "arc", "s_curve"], p=[0.4, 0.3, 0.3])
    n_lanes = int(rng.choice([1, 2], p=[0.35, 0.65]))
    lane_w = 3.5 if n_lanes == 2 else float(rng.uniform(7.4, 8.0))
    radius = float(rng.uniform(120.0, 400.0))
    goal_len = 20.0
    route_len = float(rng.uniform(110.0, 170.0))          # start to the goal region's end
    length = route_len + 60.0                              # the road runs on past the goal
    road = make_road(str(kind), length, n_lanes, lane_w, radius, bool(rng.random() < 0.5))
    v0 = float(rng.uniform(7.0, 12.0))
    v_des = float(rng.uniform(10.0, 14.0))
    s0 = 5.0
    k0 = int(rng.integers(n_lanes))
    k1 = int(rng.integers(n_lanes)) if n_lanes == 2 and rng.random() < 0.5 else k0
    goal_hi = s0 + route_len
    goal_lo = goal_hi - goal_len
    # Gamma: start lane, optionally a lane change over 40-60 m somewhere in the middle
    lc_len = float(rng.uniform(40.0, 60.0))
    lc_start = float(rng.uniform(s0 + 20.0, goal_lo - lc_len - 5.0)) if k1 != k0 else 1e9
    s_grid = np.arange(0.0, length + 1e-9, 1.0)
    w = lane_w
    gamma_off = offset_profile(s_grid, lc_start, lc_start + lc_len, k0 * w, k1 * w)
    gamma_xy = np.column_stack(road.base.to_cartesian(s_grid, gamma_off))

    def gamma_offset(s):
        return offset_profile(s, lc_start, lc_start + lc_len, k0 * w, k1 * w)

    time_limit = float(np.ceil((goal_hi - s0) / (0.6 * v_des) + 8.0))
    steps_total = int(round((time_limit + 3.0) / dt)) + 1
    t = np.arange(steps_total) * dt
    n_obs = int(rng.integers(1, 5))
    specs = []      # (s0, offset0, speed, lane_change: (t_start, duration, offset1) or None)
    block_s = float(rng.uniform(s0 + 30.0, s0 + 55.0))
    while len(specs) < n_obs:
        blocking = not specs or n_lanes == 1 or rng.random() < 0.55
        if blocking:
            if lc_start - 15.0 < block_s < lc_start + lc_len + 15.0:
                block_s = lc_start + lc_len + 15.0      # not where Gamma changes lanes
            if block_s > goal_lo - 10.0:
                break
            off = float(gamma_offset(block_s))
            if n_lanes == 1:   # parked at one edge, reaching 0.2-1.2 m into Gamma's path
                side = 1.0 if rng.random() < 0.5 else -1.0
                intrusion = float(rng.uniform(0.2, 1.2))
                off = side * (0.5 * ego_vehicle.width + 0.5 * CAR[1] - intrusion)
            else:
                lane = int(np.clip(np.round(off / w), 0, n_lanes - 1))
                off = lane * w + float(rng.uniform(-0.4, 0.4))
            v_cap = min(0.5 * v0, (goal_lo - 10.0 - block_s) / time_limit)
            speed = 0.0 if rng.random() < 0.6 or v_cap < 1.0 else float(rng.uniform(1.0, v_cap))
            specs.append((block_s, off, speed, None))
            block_s += float(rng.uniform(30.0, 55.0)) + speed * 8.0
        else:
            other = 1 - int(np.clip(np.round(float(gamma_offset(s0 + 40)) / w), 0, 1))
            s_start = float(rng.uniform(s0 + 15.0, goal_lo))
            speed = float(rng.uniform(0.2, 0.8) * v0)
            lc = None
            if rng.random() < 0.3:   # drifts into the ego's lane ahead (cut-in)
                lc = (float(rng.uniform(1.0, 6.0)), float(rng.uniform(3.0, 5.0)), (1 - other) * w)
            specs.append((s_start, other * w, speed, lc))
    if not specs:
        return None
    obstacles = []
    track_s, track_d = [], []
    for i, (sb, off, speed, lc) in enumerate(specs):
        s_t = sb + speed * t
        if lc is None:
            d_t = np.full_like(t, off)
        else:
            d_t = offset_profile(t, lc[0], lc[0] + lc[1], off, lc[2])
        s_t = np.minimum(s_t, length - 1.0)
        poses = poses_along(road.base, s_t, d_t)
        if lc is not None:
            d_dot = np.gradient(d_t, dt)
            poses[:, 2] += np.arctan2(d_dot, np.maximum(speed, 0.1))
        obstacles.append(Obstacle(id=100 + i, length=CAR[0], width=CAR[1], poses=poses,
                                  speed=np.full_like(t, speed),
                                  kind="static" if speed == 0 else "car"))
        track_s.append(s_t)
        track_d.append(d_t)
    if max(sp[2] for sp in specs) > 0.8 * v0:
        return None
    # R4: the goal region stays free
    n_lim = int(round(time_limit / dt)) + 1
    for s_t, d_t in zip(track_s, track_d):
        in_s = (s_t[:n_lim] + 0.5 * CAR[0] >= goal_lo) & (s_t[:n_lim] - 0.5 * CAR[0] <= goal_hi)
        in_d = np.abs(d_t[:n_lim] - k1 * w) < 0.5 * w + 0.5 * CAR[1]
        if np.any(in_s & in_d):
            return None
    ego_pose = poses_along(road.base, np.array([s0]), np.array([k0 * w]))[0]
    lanes = lanes_of(road)
    scenario = Scenario(
        name="", lanes=lanes, reference=gamma_xy[s_grid >= s0 - 1e-9], obstacles=obstacles,
        ego=EgoStart(x=float(ego_pose[0]), y=float(ego_pose[1]), psi=float(ego_pose[2]), v=v0),
        goal=Goal(0.0, 0.0, -0.5 * w, 0.5 * w, 0.0, time_limit),
        time_limit=time_limit, dt=dt, desired_speed=v_des,
        meta={"road": str(kind), "lanes": n_lanes, "lane_width": lane_w, "radius": radius,
              "start_lane": k0, "goal_lane": k1, "obstacles": len(obstacles),
              "lane_change": k1 != k0})
    # the goal's s-interval in Gamma's own arc length (Gamma starts at the ego, s = 0)
    scenario.prepare()
    ends = road.base.to_cartesian(np.array([goal_lo, goal_hi]), np.full(2, k1 * w))
    g_s, _ = scenario.path.to_curvilinear(*ends)
    scenario.goal = Goal(float(g_s[0]), float(g_s[1]), -0.5 * w, 0.5 * w, 0.0, time_limit)
    return scenario if corridor_exists(scenario) else None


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
