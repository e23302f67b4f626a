"""One closed-loop episode: planning problem out, trajectory in, outcome and reward.

The same object serves the in-process environment, `l2s eval` and the simulator service
(which sends `problem()` over the wire and feeds the planner's reply to `apply()`), so the
closed loop has one implementation.

Outcomes (`l2s.core.outcomes.EPISODE_OUTCOMES`; checked after every executed 0.1 s step, in
this order):
- collision: the executed ego footprint overlaps an obstacle present at that step (exact,
  python-fcl for every pair whose circumscribed circles meet);
- boundary: a footprint corner (exact projection onto Gamma) leaves the drivable area, or the
  ego leaves D_Gamma;
- success: the ego centre is inside the goal region (s and d interval on Gamma) within the
  goal's time window;
- timelimit: the time limit is reached without any of the above (truncation, not failure
  of the agent's choice);
- planner_failure: the planner found no feasible candidate even after its uniform fallback
  (its braking trajectory is not executed; the episode ends before the step). On a
  CommonRoad run such a cycle first holds the last plan: it executes the rest of the plan
  it found last (flagged `held`, a fallback cycle like the uniform one), at most
  HOLD_CYCLES cycles in a row; that plan was checked to its 3 s horizon against the same
  recorded traffic, so its next second is as safe as when it was chosen. Generated
  scenarios keep the paper's rule (`EpisodeConfig.hold_cycles`, docs/commonroad.md).
A CommonRoad import is judged by CommonRoad's own code instead (collision checker, road
boundary, `GoalRegion.is_reached`; `commonroad_verdict.py`, docs/commonroad.md).
Reward (paper): r = ds * (1 - |d|)^2 + {+1 success, -1 collision/boundary/planner_failure},
ds = progress along Gamma over the cycle divided by the goal's s_lo (so it sums to 1 at the
goal), d = lateral offset / 5 m clipped to [-1, 1]. With `fallback_penalty` p > 0 (training),
a cycle that needed the uniform fallback also costs p (an "error" that does not end the run).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from l2s.core.action import AGENT_DOMAINS, PAPER_DOMAIN
from l2s.core.boxes import box_corners, box_distance, footprint_collides
from l2s.core.geometry import cartesian_to_frenet_state
from l2s.core.outcomes import CANDIDATE_CLASSES, ERROR
from l2s.core.setting import needs_goal
from l2s.planner.config import PlannerConfig
from l2s.planner.planner import Planner, PlanResult
from l2s.planner.problem import FrenetState, Obstacles, PlanningProblem
from l2s.sim import observation as obsmod
from l2s.sim.commonroad_verdict import CommonRoadJudge
from l2s.sim.scenario import Scenario
from l2s.sim import ks_model
from l2s.sim.envelope import goal_arrival, scenario_domain
from l2s.sim.tracking import AUTO, TRACKING_MODES, resolve_tracking, track_single_track

D_NORM = 5.0
OBSTACLE_RADIUS = 100.0      # obstacles farther than this (centre distance) are not planned for


@dataclass(frozen=True)
class EpisodeConfig:
    setting: str = "B800"
    replan_steps: int = 1
    tracking: str = AUTO          # ks for CommonRoad scenarios, perfect for generated ones
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # reward for a cycle whose own candidates were all infeasible (the planner had to fall
    # back to uniform sampling): the paper's "error" penalty without ending the episode.
    # 0 in evaluation (the paper's reward); the training environment uses 1.
    fallback_penalty: float = 0.0
    # where the agent's proposal lives on a CommonRoad run: "paper" (the paper's fixed domain,
    # what an agent trained on the synthetic suite alone knows) or "scene" (the scene's
    # domain, for an agent trained on real files; checkpoints record which)
    agent_domain: str = "paper"
    # cycles in a row that may execute the rest of the last plan where the planner found
    # none (None: HOLD_CYCLES for CommonRoad runs, 0 for generated ones)
    hold_cycles: int | None = None

    def validate(self) -> "EpisodeConfig":
        if self.tracking not in (AUTO, *TRACKING_MODES):
            raise ValueError(f"tracking must be one of {(AUTO, *TRACKING_MODES)}, "
                             f"got {self.tracking!r}")
        if self.agent_domain not in AGENT_DOMAINS:
            raise ValueError(f"agent_domain must be one of {AGENT_DOMAINS}, "
                             f"got {self.agent_domain!r}")
        if self.hold_cycles is not None and not 0 <= self.hold_cycles <= 29:
            raise ValueError(f"hold_cycles must be in [0, 29], got {self.hold_cycles}")
        if not 1 <= self.replan_steps <= 10:
            raise ValueError(f"replan_steps must be in [1, 10], got {self.replan_steps}")
        return self


HELD = "held"               # a cycle's fallback: it executed the rest of the last plan
HOLD_CYCLES = 10            # CommonRoad runs: at most this many cycles in a row hold a plan
# m; a plan is held only while the car's footprint is this close to the plan's (its farthest
# corner, see Episode._held_plan): half the tracking margin the plan was checked with, the
# other half left for the step it is held
HOLD_MAX_OFFSET = 0.5 * ks_model.TRACKING_MARGIN

STANDSTILL_SPEED = 0.1      # m/s; below it the car is taken to stand (see at_rest)


def at_rest(frenet: tuple) -> tuple:
    """A tracked state below STANDSTILL_SPEED as the standing car it is: no braking
    deceleration (a held brake does not pull a standing car backwards) and no lateral rates.
    Without this, the last step's braking (-0.1 m/s^2 at 0.007 m/s, DEU_Muc-18 behind its
    leader) makes every "stay" candidate's quartic dip below zero speed, a reversal the
    kinematic check rejects, so a car that stopped behind traffic could never wait there."""
    s, sd, sdd, d, dd, ddd = frenet
    if sd >= STANDSTILL_SPEED:
        return frenet
    return (s, max(sd, 0.0), max(sdd, 0.0), d, 0.0, 0.0)


class Episode:
    """One run. `rng` is the run's generator for the `random` setting (default: seeded with
    the planner's config.seed); evaluations seed it per scenario (see evaluate.py)."""

    def __init__(self, scenario: Scenario, config: EpisodeConfig | None = None,
                 planner: Planner | None = None, rng: np.random.Generator | None = None):
        self.config = (config or EpisodeConfig()).validate()
        self.tracking = resolve_tracking(self.config.tracking, scenario)
        self.planner = planner or Planner(self.config.planner)
        if self.tracking == "ks":
            # plan the rear axle, within what the KS car's steering can follow
            ks_config = ks_model.planning_config(self.planner.config)
            if ks_config != self.planner.config:
                self.planner = Planner(ks_config)
        pc = self.planner.config
        self.rng = rng if rng is not None else np.random.default_rng(pc.seed)
        self.scenario = scenario.prepare(pc.horizon)
        self.n_plan = self.planner.t.shape[0]
        sc = self.scenario
        self.path, self.road, self.goal = sc.path, sc.road, sc.goal
        # the footprint that is checked is the car's own (the planner's may carry a margin)
        self.vehicle = ks_model.ks_vehicle() if self.tracking == "ks" else pc.vehicle
        # CommonRoad imports are judged by CommonRoad's own code at every step
        self.judge = (CommonRoadJudge(sc.commonroad, self.vehicle)
                      if sc.commonroad is not None else None)
        self._precompute_obstacles()
        self.pieces = obsmod.lanelet_pieces(self.path, sc.lanes)
        self._corner_speeds = (ks_model.corner_speeds(self.path, ks_model.CORNER_KAPPA_DOT)
                               if self.tracking == "ks" else None)
        self._proposal_caps = (ks_model.proposal_speed_caps(self.path)
                               if self.tracking == "ks" else None)
        e = sc.ego
        self.cart = {"x": e.x, "y": e.y, "psi": e.psi, "v": e.v, "a": e.a, "kappa": 0.0}
        if self.tracking == "ks":
            self.cart = ks_model.initial_state(e.x, e.y, e.psi, e.v, e.a)
        px, py = self._planned_point()
        s, sd, sdd, d, dd, ddd = (float(v) for v in cartesian_to_frenet_state(
            self.path, px, py, e.psi, e.v, e.a, self.cart["kappa"]))
        self.frenet = at_rest((s, max(sd, 0.0), sdd, d, dd, ddd))
        self.s_start = s
        self.step_index = 0
        self.done = False
        self.outcome: str | None = None
        self.reason = ""
        self.last_reward = 0.0
        self.ego_log = [self._log_row()]
        self.cycles: list[dict] = []
        self.min_obstacle_distance = np.inf
        # the last plan the planner found (held where a cycle finds none; hold_plan)
        self._plan: dict[str, np.ndarray] | None = None
        self._plan_age = 0          # steps of it already executed
        self._held = 0              # consecutive cycles that held it

    # ----------------------------------------------------------- precompute
    def _precompute_obstacles(self):
        """Each moving obstacle's (s, d), its rate and its heading relative to Gamma at
        every step; each static obstacle's once (memory grows with moving obstacles x steps
        and static obstacles, not static obstacles x steps)."""
        sc = self.scenario
        poses, present = sc._dyn_poses, sc._dyn_present
        k, n = poses.shape[:2]
        sd = np.full((k, n, 2), np.nan)
        if k:
            s, d = self.path.to_curvilinear(np.where(present, poses[..., 0], 0.0),
                                            np.where(present, poses[..., 1], 0.0))
            sd[..., 0] = np.where(present, s, np.nan)
            sd[..., 1] = np.where(present, d, np.nan)
        self._obs_sd = sd
        self._obs_sd_dot = np.gradient(sd, sc.dt, axis=1) if n > 1 else np.zeros_like(sd)
        self._obs_sd_dot = np.nan_to_num(self._obs_sd_dot)
        theta = self.path.heading_at(np.nan_to_num(sd[..., 0]))
        self._obs_rel_heading = np.arctan2(np.sin(poses[..., 2] - theta),
                                           np.cos(poses[..., 2] - theta))
        ps = sc._static_poses
        self._static_sd = np.zeros((ps.shape[0], 2))
        self._static_rel_heading = np.zeros(ps.shape[0])
        if ps.shape[0]:
            s, d = self.path.to_curvilinear(ps[:, 0], ps[:, 1])
            self._static_sd = np.column_stack([s, d])
            theta = self.path.heading_at(np.asarray(s, float))
            self._static_rel_heading = np.arctan2(np.sin(ps[:, 2] - theta),
                                                  np.cos(ps[:, 2] - theta))

    def _obstacle_frenet(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, d), their rates and the relative heading of every obstacle at step i."""
        sc = self.scenario
        return (sc._merge(self._obs_sd[:, i], self._static_sd),
                sc._merge(self._obs_sd_dot[:, i], 0.0),
                sc._merge(self._obs_rel_heading[:, i], self._static_rel_heading))

    @property
    def t(self) -> float:
        return self.step_index * self.scenario.dt

    # ------------------------------------------------------------ interfaces
    def problem(self, for_agent: bool = True) -> PlanningProblem:
        """The planning problem for the current cycle (nearby obstacles only), as the
        episode's agent plans it; `for_agent=False`: as built for an agent of the paper's
        domain (what the simulator service sends; the goal message names the agent's)."""
        poses, present = self.scenario.obstacle_window(self.step_index, self.n_plan)
        dims = self.scenario.obstacle_dims
        if poses.shape[0]:
            dist2 = (poses[:, :, 0] - self.cart["x"]) ** 2 + (poses[:, :, 1] - self.cart["y"]) ** 2
            keep = (present & (dist2 <= OBSTACLE_RADIUS ** 2)).any(axis=1)
            obstacles = Obstacles(poses[keep], dims[keep])
        else:
            obstacles = Obstacles(np.zeros((0, self.n_plan, 3)), np.zeros((0, 2)))
        v_des = self.desired_speed()
        if self._corner_speeds is not None:      # KS: corners slowly enough to steer in
            v_des = min(v_des, float(np.interp(self.frenet[0], self.path.s,
                                               self._corner_speeds)))
        max_proposal = None
        if self._proposal_caps is not None:      # KS: the agent's speed within the corners
            max_proposal = ks_model.max_proposal_speed(
                v_des, float(np.interp(self.frenet[0], self.path.s, self._proposal_caps)))
        rule = self.scenario.speed_rule
        domain, fallback_domain = PAPER_DOMAIN, None
        if self.tracking == "ks":
            # CommonRoad, uniform settings: the action domain follows the scene. Settings that
            # plan around the proposal of an agent of the paper's domain (the synthetic
            # suite's) keep that domain with their first uniform fallback (with the scene's
            # domain for that fallback, RL2 lost DEU_Flensburg); the scene's domain is their
            # second fallback, tried only where the first finds nothing (docs/commonroad.md).
            # An agent trained in the scene's domain proposes there (PlanningProblem.for_agent)
            cruise = rule.cruise_at(self.frenet[0]) if rule is not None else v_des
            scene = scenario_domain(self.path, self.road, self.frenet[0], self.frenet[3],
                                    (self.frenet[1], v_des, cruise),
                                    self.planner.config.vehicle.half_width)
            if needs_goal(self.config.setting):
                fallback_domain = scene
            else:
                domain = scene
        arrival = None
        if self.scenario.commonroad is not None and rule is not None:
            # the run ends in the goal (envelope.py); the rule knows its kind and velocity
            arrival = goal_arrival(self.goal, rule.positioned, rule.goal_velocity, self.t,
                                   rule.goal_orientation)
        problem = PlanningProblem(path=self.path, road=self.road, ego=FrenetState(*self.frenet),
                                  obstacles=obstacles, desired_speed=v_des,
                                  max_proposal_speed=max_proposal, domain=domain,
                                  arrival=arrival, fallback_domain=fallback_domain)
        return problem.for_agent(self.config.agent_domain) if for_agent else problem

    def desired_speed(self) -> float:
        """The scenario's desired speed; for a goal with a time window opening later
        (CommonRoad benchmarks) the speed that reaches the goal region's middle at the
        window's middle, capped by the desired speed. A CommonRoad import's speed rule
        (speed_rule.py) decides its desired speed itself."""
        if self.scenario.speed_rule is not None:
            return self.scenario.speed_rule.desired(self.frenet[0], self.t, self.goal,
                                                    self.frenet[1])
        v = self.scenario.desired_speed
        g = self.goal
        if g.t_lo > 0.0:
            dt_left = max(0.5 * (g.t_lo + g.t_hi) - self.t, 0.5)
            v = float(np.clip((0.5 * (g.s_lo + g.s_hi) - self.frenet[0]) / dt_left, 0.0, v))
        return v

    def observation(self) -> dict[str, np.ndarray]:
        sc = self.scenario
        i = min(self.step_index, sc._n - 1)
        fut = min(i + 15, sc._n - 1)
        s = self.frenet[0]
        theta = float(self.path.heading_at(np.array([s]))[0])
        rel = float(np.arctan2(np.sin(self.cart["psi"] - theta), np.cos(self.cart["psi"] - theta)))
        ego = obsmod.ego_vector(self.frenet, self.path, self.road, self.goal, self.t,
                                sc.time_limit, sc.desired_speed, rel)
        present = sc.obstacle_state(i)[2] if len(sc.obstacles) else np.zeros(0, bool)
        sd, sd_dot, rel_heading = self._obstacle_frenet(i)
        obs, obs_mask = obsmod.obstacle_set(
            s, self.frenet[1], np.nan_to_num(sd), sd_dot, rel_heading,
            np.nan_to_num(self._obstacle_frenet(fut)[0]), sc.obstacle_dims, present)
        lan, lan_mask = obsmod.lanelet_set(s, self.pieces)
        return {"ego": ego, "obstacles": obs, "obstacles_mask": obs_mask,
                "lanelets": lan, "lanelets_mask": lan_mask}

    def run_cycle(self, goal=None) -> tuple[float, bool, bool, dict]:
        """Plan with the episode's setting (around `goal` for RL settings) and execute."""
        result = self.planner.plan(self.problem(), self.config.setting, goal, self.rng)
        return self.apply(result)

    def apply(self, result: PlanResult) -> tuple[float, bool, bool, dict]:
        """Execute a plan for one replanning interval; (reward, terminated, truncated, info)."""
        return self.apply_plan(result.trajectory, result.stats.to_dict())

    def apply_plan(self, traj: dict[str, np.ndarray], stats: dict) -> tuple[float, bool, bool, dict]:
        """The same with the plan as plain data (what arrives from the planner service)."""
        if self.done:
            raise RuntimeError("episode is over; reset before stepping")
        self.cycles.append(stats)
        s_before = self.frenet[0]
        k_max = self.config.replan_steps
        if stats["fallback"] == "brake":
            held = self._held_plan(k_max)
            if held is None:
                return self._finish("planner_failure", s_before, stats)
            traj = held
            stats["fallback"] = HELD      # in place: a service adds its timings to this dict
        else:
            self._plan, self._plan_age, self._held = traj, 0, 0
        self._plan_age += k_max
        tracked = None
        if self.tracking == "single_track":
            tracked = track_single_track(self.cart, traj, k_max, self.scenario.dt, self.vehicle)
        elif self.tracking == "ks":
            tracked = ks_model.track_ks(self.cart, traj, k_max, self.scenario.dt)
        for k in range(1, k_max + 1):
            self.step_index += 1
            if tracked is None:
                self.frenet = tuple(float(traj[key][k]) for key in
                                    ("s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot"))
                self.cart = {key: float(traj[src][k]) for key, src in
                             (("x", "x"), ("y", "y"), ("psi", "psi"), ("v", "v"),
                              ("a", "a"), ("kappa", "kappa"))}
            else:
                self.cart = tracked[k - 1]
                c = self.cart
                px, py = self._planned_point()
                fs = cartesian_to_frenet_state(self.path, px, py, c["psi"], c["v"], c["a"],
                                               c["kappa"])
                self.frenet = at_rest(tuple(float(v) for v in fs))
            self.ego_log.append(self._log_row())
            outcome = self._check_step()
            if outcome is not None:
                return self._finish(outcome, s_before, stats)
        return self._finish(None, s_before, stats)

    def _held_plan(self, steps: int) -> dict[str, np.ndarray] | None:
        """The rest of the last plan, from where the car should be on it now, or None where
        holding is off, there is none, it has been held HOLD_CYCLES cycles already, or the
        car has left it: its footprint's farthest corner more than HOLD_MAX_OFFSET (half the
        tracking margin) from where the plan has it, bounded for a small turn by the planned
        point's offset plus the heading error times that corner's distance from the point.
        Why a corner and not the point: the plan was checked with the tracking margin, and a
        car that slid off it while braking hard at a walking pace (CHN_Sha-9) or whose
        heading lagged 0.03 rad behind a plan that reversed its lateral motion (DEU_Muc-14_1,
        RL2: 2 cm at the rear axle, 12 cm at the front corner, then 0.05 rad and 20 cm one
        step later) went off the road on it."""
        limit = self.config.hold_cycles
        if limit is None:
            limit = HOLD_CYCLES if self.tracking == "ks" else 0
        if self._plan is None or self._held >= limit:
            return None
        n = self._plan["t"].shape[0]
        if n - self._plan_age <= steps:
            return None
        o = self._plan_age
        rest = {k: np.asarray(v)[o:] for k, v in self._plan.items()}
        rest["t"] = rest["t"] - rest["t"][0]
        px, py = self._planned_point()
        off = float(np.hypot(px - rest["x"][0], py - rest["y"][0]))
        turn = abs(float(np.angle(np.exp(1j * (self.cart["psi"] - rest["psi"][0])))))
        if off + turn * self._corner_lever() > HOLD_MAX_OFFSET:
            return None                   # the car is no longer on that plan
        self._held += 1
        return rest

    def _corner_lever(self) -> float:
        """Distance from the planned point (`_planned_point`) to the footprint's farthest
        corner: how far a heading error of one radian moves that corner."""
        ahead = ks_model.bmw_320i().b if self.tracking == "ks" else 0.0
        return float(np.hypot(ahead + 0.5 * self.vehicle.length, 0.5 * self.vehicle.width))

    def _planned_point(self) -> tuple[float, float]:
        """Where the planned point of `cart` (the centre state) is: the rear axle for the KS
        model (the point of the car that never slips), else the centre."""
        c = self.cart
        return ks_model.rear_axle(c) if self.tracking == "ks" else (c["x"], c["y"])

    # -------------------------------------------------------------- checks
    def _check_step(self) -> str | None:
        c = self.cart
        poses, speed, present = self.scenario.obstacle_state(self.step_index)
        idx = np.flatnonzero(present)
        if idx.size:
            dims = self.scenario.obstacle_dims[idx]
            # clearance of the executed footprint (what the car drove, not what was planned)
            dist = box_distance(c["x"], c["y"], np.cos(c["psi"]), np.sin(c["psi"]),
                                self.vehicle.half_length, self.vehicle.half_width,
                                poses[idx, 0], poses[idx, 1], np.cos(poses[idx, 2]),
                                np.sin(poses[idx, 2]), 0.5 * dims[:, 0], 0.5 * dims[:, 1])
            self.min_obstacle_distance = min(self.min_obstacle_distance, float(dist.min()))
        if self.judge is not None:
            return self._judged_step(c)
        if idx.size and footprint_collides(c["x"], c["y"], c["psi"], self.vehicle.length,
                                           self.vehicle.width, poses[idx], dims):
            return "collision"
        if self._off_road():
            return "boundary"
        s, d = self.frenet[0], self.frenet[3]
        if self.goal.reached(s, d, self.t):
            return "success"
        return self._time_up()

    def _judged_step(self, c: dict) -> str | None:
        """A CommonRoad import: collision, road boundary and goal as CommonRoad decides them
        (its collision checker with the file's exact shapes, the triangulated road boundary
        its solution checker uses, `GoalRegion.is_reached`). Leaving Gamma's domain also ends
        the run as `boundary` (l2s cannot plan there); `reason` says which it was."""
        k = self.step_index
        if self.judge.collides(k, c):
            return "collision"
        if self.judge.off_road(k, c):
            return "boundary"
        if self._left_domain():
            self.reason = "left the reference path's curvilinear domain"
            return "boundary"
        if self.judge.goal_reached(k, c):
            return "success"
        return self._time_up()

    def _time_up(self) -> str | None:
        return "timelimit" if self.t >= self.scenario.time_limit - 1e-9 else None

    def _corners_curvilinear(self):
        c = self.cart
        corners = box_corners(c["x"], c["y"], np.cos(c["psi"]), np.sin(c["psi"]),
                              self.vehicle.half_length, self.vehicle.half_width)
        return self.path.to_curvilinear(corners[:, 0], corners[:, 1], s_hint=self.frenet[0])

    def _left_domain(self) -> bool:
        s_c, d_c = self._corners_curvilinear()
        return not bool(np.all(self.path.in_domain(s_c, d_c)))

    def _off_road(self) -> bool:
        s_c, d_c = self._corners_curvilinear()
        if not np.all(self.path.in_domain(s_c, d_c)):
            return True
        left, right = self.road.at(self.path, s_c)
        return bool(np.any(d_c > left + 1e-9) or np.any(d_c < right - 1e-9))

    def abort(self, reason: str) -> None:
        """End the episode for an infrastructure reason (a peer went away): outcome `error`."""
        self.done = True
        self.outcome = ERROR
        self.reason = reason

    def _finish(self, outcome, s_before, stats) -> tuple[float, bool, bool, dict]:
        ds = (self.frenet[0] - s_before) / max(self.goal.s_lo - self.s_start, 1.0)
        dn = min(abs(self.frenet[3]) / D_NORM, 1.0)
        reward = ds * (1.0 - dn) ** 2
        terminated = truncated = False
        if outcome is not None:
            self.done = True
            self.outcome = outcome
            if outcome == "success":
                reward += 1.0
            elif outcome == "timelimit":
                truncated = True
            else:
                reward -= 1.0
            terminated = outcome != "timelimit"
        if stats["fallback"] == "uniform":
            reward -= self.config.fallback_penalty
        self.last_reward = float(reward)
        # timings stay in self.cycles: step info must be deterministic (gymnasium's checker)
        info = {"stats": {k: v for k, v in stats.items() if k != "runtime_ms"},
                "outcome": outcome, "t": self.t, "s": self.frenet[0], "d": self.frenet[3]}
        return float(reward), terminated, truncated, info

    def _log_row(self) -> dict:
        c = self.cart
        row = {"t": round(self.t, 6), "x": c["x"], "y": c["y"], "psi": c["psi"], "v": c["v"],
               "a": c["a"], "kappa": c["kappa"], "s": self.frenet[0], "d": self.frenet[3]}
        if "delta" in c:            # the KS steering angle (what a CommonRoad solution exports)
            row["delta"] = c["delta"]
        return row

    # --------------------------------------------------------------- summary
    def summary(self) -> dict:
        cyc = self.cycles
        speeds = {}
        for t_at in (3, 5, 7):
            row = next((r for r in self.ego_log if abs(r["t"] - t_at) < 1e-6), None)
            speeds[str(t_at)] = None if row is None else round(row["v"], 3)
        return {
            "scenario": self.scenario.name, "setting": self.config.setting,
            "outcome": self.outcome, "reason": self.reason, "cycles": len(cyc),
            "time": round(self.t, 3),
            "speed_at_s": speeds,
            "min_obstacle_distance_m": (None if not np.isfinite(self.min_obstacle_distance)
                                        else round(float(self.min_obstacle_distance), 4)),
            "candidates": int(sum(c["candidates"] for c in cyc)),
            "counts": {k: int(sum(c["counts"][k] for c in cyc))
                       for k in CANDIDATE_CLASSES},
            "fallback_cycles": int(sum(c["fallback"] != "none" for c in cyc)),
            "held_cycles": int(sum(c["fallback"] == HELD for c in cyc)),
            "runtime_ms": [c["runtime_ms"]["total"] for c in cyc],
        }
