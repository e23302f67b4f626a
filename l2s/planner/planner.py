"""One planning cycle: sample goals, generate, check, collide, cost, select (docs/planner.md).

The final choice is the argmin of the analytic cost over feasible candidates; it never
depends on which goal the agent proposed. If nothing is feasible the planner re-plans with
uniform sampling (flagged `uniform`), and if still nothing is feasible it returns a braking
trajectory along Gamma (flagged `brake`) that the caller executes regardless.

The planner holds no state between cycles: the generator of the `random` setting belongs to
the run and is passed to `plan` (one per episode, seeded by the caller's rule).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from l2s.core.outcomes import CANDIDATE_CLASSES, FEASIBLE, OBSTACLE
from l2s.core.setting import parse_setting
from l2s.planner import checks
from l2s.planner.buffers import X, Y, Scratch
from l2s.planner.collision import (obstacle_table, screen, trajectory_obstacle_distance,
                                        verify_trajectory_fcl)
from l2s.planner.config import PlannerConfig
from l2s.planner.cost import TERMS, cost_terms, cycle_cost
from l2s.planner.footprint import footprint_trajectory, to_footprint_centres, trajectory_heading
from l2s.planner.generation import generate, time_grid, trajectory
from l2s.planner.problem import PlanningProblem
from l2s.planner.sampling import (adaptive_layer_goals, adaptive_start_layer,
                                  clamp_proposal_speed, distinct_goals, proposal_speed_ceiling,
                                  reachable_speeds, required_proposal, sample_goals,
                                  uniform_goals, within_reach)


@dataclass
class CycleStats:
    """Plain per-cycle record (JSON-ready via to_dict)."""

    setting: str
    candidates: int
    counts: dict[str, int]
    chosen_goal: list[float]
    chosen_class: str
    chosen_cost: dict[str, float]
    fallback: str = "none"                 # none | uniform | brake
    fallback_candidates: int = 0
    fallback_feasible: int = 0
    min_obstacle_distance: float | None = None
    fcl_verified: bool | None = None
    runtime_ms: dict[str, float] = field(default_factory=dict)
    layer: int | None = None               # adaptive settings: the layer it widened to

    def to_dict(self) -> dict:
        # flat and shallow: dataclasses.asdict deep-copies and costs ~0.2 ms per cycle
        return {"setting": self.setting, "candidates": self.candidates,
                "counts": dict(self.counts), "chosen_goal": list(self.chosen_goal),
                "chosen_class": self.chosen_class, "chosen_cost": dict(self.chosen_cost),
                "fallback": self.fallback, "fallback_candidates": self.fallback_candidates,
                "fallback_feasible": self.fallback_feasible,
                "min_obstacle_distance": self.min_obstacle_distance,
                "fcl_verified": self.fcl_verified, "runtime_ms": dict(self.runtime_ms),
                **({} if self.layer is None else {"layer": self.layer})}


@dataclass
class Evaluation:
    """Every candidate of one goal set, generated, checked and costed (row i of goals,
    classes, terms and cost is candidate i; its states are column rows[i] of `states`)."""

    goals: np.ndarray                      # (N, 3) d, s_dot, tau
    states: np.ndarray                     # (F, U, T) per-step states of the distinct goals,
                                           # fields in buffers.FIELDS
    classes: np.ndarray                    # (N,) int8 codes of core.outcomes.CANDIDATE_CLASSES
    terms: dict[str, np.ndarray]           # cost term name -> (N,); clearance 0 where unscreened
    cost: np.ndarray                       # (N,) weighted sum of the terms
    rows: np.ndarray | None = None         # (N,) candidate i's column of `states` (None: i)
    arrives: np.ndarray | None = None      # (N,) bool: its plan reaches the arrival box
                                           # (None: no candidate does)

    def feasible(self) -> np.ndarray:
        """Indices of the feasible candidates."""
        return np.flatnonzero(self.classes == FEASIBLE)

    def candidate_states(self, field_index: int) -> np.ndarray:
        """One field's (N, T) series for every candidate, a new array."""
        a = self.states[field_index]
        return a.copy() if self.rows is None else a[self.rows]

    @staticmethod
    def concat(parts: list["Evaluation"]) -> "Evaluation":
        """Goal sets evaluated one after another, as one (the adaptive setting's rings)."""
        if len(parts) == 1:
            return parts[0]
        rows = None
        if any(p.rows is not None for p in parts):
            columns = np.cumsum([0] + [p.states.shape[1] for p in parts])
            rows = np.concatenate([
                (np.arange(p.goals.shape[0]) if p.rows is None else p.rows) + columns[k]
                for k, p in enumerate(parts)])
        return Evaluation(
            goals=np.concatenate([p.goals for p in parts]),
            states=np.concatenate([p.states for p in parts], axis=1),
            classes=np.concatenate([p.classes for p in parts]),
            terms={k: np.concatenate([p.terms[k] for p in parts]) for k in parts[0].terms},
            cost=np.concatenate([p.cost for p in parts]), rows=rows,
            arrives=None if all(p.arrives is None for p in parts) else np.concatenate([
                np.zeros(p.goals.shape[0], bool) if p.arrives is None else p.arrives
                for p in parts]))


# what a viewer draws of a trajectory: every 5th of the 31 poses and the last (7 poses, 0.5 s
# apart; the quintic polynomials are smooth at that spacing)
VIEW_STRIDE = 5


def view_steps(n_steps: int, stride: int = VIEW_STRIDE) -> list[int]:
    """The step indices a downsampled drawing keeps: every `stride`-th and the last."""
    return sorted(set(range(0, n_steps, max(int(stride), 1))) | {n_steps - 1})


@dataclass
class PlanResult:
    trajectory: dict[str, np.ndarray]
    stats: CycleStats
    goals: np.ndarray
    classes: np.ndarray
    candidate_xy: tuple[np.ndarray, np.ndarray] | None = None

    def candidate_poses(self, stride: int = VIEW_STRIDE) -> np.ndarray:
        """The kept candidates (plan(keep_candidates=True)) as (N, P, 2) x, y of every
        `stride`-th step and the last one: what a viewer draws, at a fraction of the size."""
        if self.candidate_xy is None:
            raise ValueError("plan(..., keep_candidates=True) keeps the candidates")
        xs, ys = self.candidate_xy
        steps = view_steps(xs.shape[1], stride)
        return np.stack([xs[:, steps], ys[:, steps]], axis=-1)



class Planner:
    """Holds the configuration and its time grid; nothing that changes between cycles but
    the memory its candidates are written to (`buffers.Scratch`, never read before it is
    written)."""

    def __init__(self, config: PlannerConfig | None = None):
        self.config = config or PlannerConfig()
        self.t = time_grid(self.config.horizon, self.config.dt)
        self._scratch = Scratch()

    def evaluate(self, problem: PlanningProblem, goals: np.ndarray, timer: dict,
                 obs_table: np.ndarray, screen_all: bool = False) -> Evaluation:
        """Generate, check and cost every candidate (the argmin is taken by the caller).
        Only candidates that pass the earlier checks are screened against the obstacles
        (the others' class is decided, and their cost has no clearance term) unless
        `screen_all` (the braking answer reports its cost whatever its class). Equal goals
        are worked out once (`sampling.distinct_goals`) and their results given to each:
        the same classes, terms and costs as evaluating every row."""
        cfg, veh = self.config, self.config.vehicle
        ego = np.array(problem.ego.as_tuple())
        t0 = time.perf_counter()
        repeats = distinct_goals(goals)
        work = goals if repeats is None else goals[repeats[0]]
        limits = self._limits(problem)
        buf, gen_terms, kinematic = generate(
            problem.path, ego, work, self.t, problem.desired_speed, limits,
            coarse=not screen_all, out=self._scratch.take(work.shape[0], self.t.shape[0]))
        t1 = time.perf_counter()
        flags = checks.check(buf, problem.path, problem.road, limits, kinematic)
        to_footprint_centres(buf, veh)     # the screen sees the footprint where it stands
        t2 = time.perf_counter()
        obstacle, penalty = screen(buf, obs_table, veh, cfg.clearance_margin,
                                   None if screen_all else ~flags[:, :3].any(axis=1))
        t3 = time.perf_counter()
        classes = checks.classify(flags[:, 0], flags[:, 1], flags[:, 2], obstacle)
        terms = cost_terms(gen_terms, penalty, cfg.dt)
        cost = cycle_cost(gen_terms, terms["clearance"], cfg.weights)
        rows = None
        arrives = flags[:, 3] if problem.arrival is not None else None
        if repeats is not None:            # every candidate gets its distinct goal's results
            rows = repeats[1]
            classes, cost = classes[rows], cost[rows]
            arrives = None if arrives is None else arrives[rows]
            terms = {k: v[rows] for k, v in terms.items()}
        t4 = time.perf_counter()
        for key, a, b in (("generate", t0, t1), ("check", t1, t2), ("collide", t2, t3),
                          ("cost", t3, t4)):
            timer[key] = timer.get(key, 0.0) + (b - a) * 1e3
        return Evaluation(goals=goals, states=buf, classes=classes, terms=terms, cost=cost,
                          rows=rows, arrives=arrives)

    def _limits(self, problem: PlanningProblem) -> np.ndarray:
        return checks.check_limits(problem.path, self.config.vehicle,
                                   self.config.min_speed_for_curvature, self.config.dt,
                                   self.config.start_boundary_slack, problem.arrival)

    def _select(self, problem: PlanningProblem, ev: Evaluation, timer: dict, obs_table
                ) -> tuple[int | None, dict | None, tuple | None]:
        """Cheapest feasible candidate that also passes the exact (fcl) check: its index,
        trajectory and footprint (`_footprint`), or Nones. Where some feasible plans reach
        the arrival box (`problem.Arrival`: the goal, in its window), the cheapest of those
        comes first: the goal is the problem's, the cost only ranks ways to it (a cheaper
        plan that keeps to the desired speed ended DEU_Muc-7_1 1.7 m short when its window
        closed)."""
        t0 = time.perf_counter()
        feasible = ev.feasible()
        chosen, traj, foot = None, None, None
        if feasible.size:
            order = feasible[np.argsort(ev.cost[feasible], kind="stable")]
            if ev.arrives is not None:
                arrive = ev.arrives[order]
                if arrive.any():
                    order = np.concatenate([order[arrive], order[~arrive]])
            tries = order if self.config.verify_with_fcl else order[:1]
            for idx in tries:
                traj = trajectory(problem.path, problem.ego.as_tuple(), ev.goals[idx], self.t)
                foot = self._footprint(traj)
                if not self.config.verify_with_fcl or verify_trajectory_fcl(
                        foot[0], problem.obstacles.poses, problem.obstacles.dims, obs_table,
                        self.config.vehicle, heading=foot[1]):
                    chosen = int(idx)
                    break
                ev.classes[idx] = OBSTACLE
        timer["select"] = timer.get("select", 0.0) + (time.perf_counter() - t0) * 1e3
        if chosen is None:
            return None, None, None
        return chosen, traj, foot

    def _short_of_goal(self, problem: PlanningProblem, ev: Evaluation, chosen: int) -> bool:
        """Does the choice miss a goal whose window closes within this plan's horizon? Then
        the adaptive setting widens on (a plan that gets there may lie a ring further out):
        with the proposal's ring alone RLA passed CHN_Sha-15_3's goal region 0.1 s before
        the one moment it had to be in it, where B800 and RL2 were."""
        box = problem.arrival
        return (box is not None and box.t_hi <= self.config.horizon
                and not (ev.arrives is not None and ev.arrives[chosen]))

    def _reachable(self, domain, problem: PlanningProblem):
        """A uniform grid's domain: a scene's with its taus up to the config's
        `scene_grid_tau_max` and the speeds the car can reach within them
        (`sampling.reachable_speeds`), the paper's as it is."""
        veh = self.config.vehicle
        return reachable_speeds(domain, problem.ego.s_dot, veh.a_max, veh.v_switch,
                                self.config.scene_grid_tau_max)

    def _footprint(self, traj: dict) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
        """The trajectory at the footprint centre and its heading's (cos, sin): what the
        exact check and the clearance read (worked out once per trajectory)."""
        heading = trajectory_heading(traj)
        return footprint_trajectory(traj, self.config.vehicle, heading), heading

    def _widen(self, problem: PlanningProblem, setting: str, goal, timer: dict, obs_table
               ) -> tuple[Evaluation, int | None, dict | None, tuple | None, int]:
        """The adaptive setting: the proposal alone (or, on a CommonRoad run, the rings up to
        `sampling.adaptive_start_layer` for a proposal slower than it could be), then one more
        neighbourhood ring at a time while nothing evaluated so far is feasible, or while the
        choice misses a goal whose window closes within the horizon (`_short_of_goal`; each
        goal evaluated once). Returns everything evaluated, the choice (None: no ring had a
        feasible candidate), its trajectory and footprint, and the layer reached."""
        g = required_proposal(setting, goal, problem.domain)
        top = parse_setting(setting).size
        start = adaptive_start_layer(
            g, problem.ego.s_dot, problem.desired_speed, self.config.proposal_reach, top,
            proposal_speed_ceiling(problem.max_proposal_speed, problem.domain))
        parts: list[Evaluation] = []
        chosen, traj, foot = None, None, None
        for layer in range(start, top + 1):
            rings = range(layer + 1) if layer == start else (layer,)
            goals = np.concatenate([adaptive_layer_goals(g, k, problem.domain) for k in rings])
            parts.append(self.evaluate(problem, goals, timer, obs_table))
            ev = Evaluation.concat(parts)
            chosen, traj, foot = self._select(problem, ev, timer, obs_table)
            if chosen is not None and not self._short_of_goal(problem, ev, chosen):
                break
            parts = [ev]          # keep the classes _select updated (fcl rejections)
        return ev, chosen, traj, foot, layer

    def plan(self, problem: PlanningProblem, setting: str, goal=None,
             rng: np.random.Generator | None = None, keep_candidates: bool = False
             ) -> PlanResult:
        """One cycle. `goal`: the agent's proposal (RL settings). `rng`: the run's generator
        for the `random` setting; without one, a fresh generator seeded with config.seed (so
        a single call reproduces alone, and a run that plans many cycles passes its own)."""
        start = time.perf_counter()
        problem.validate(self.t.shape[0])
        self._scratch.start()
        try:
            return self._plan(problem, setting, goal, rng, keep_candidates, start)
        finally:
            self._scratch.finish()

    def _plan(self, problem: PlanningProblem, setting: str, goal, rng, keep_candidates: bool,
              start: float) -> PlanResult:
        cfg = self.config
        kind = parse_setting(setting).kind
        timer: dict[str, float] = {}
        obs_table = obstacle_table(problem.obstacles.poses, problem.obstacles.dims)
        if rng is None and kind == "random":
            rng = np.random.default_rng(cfg.seed)
        domain = problem.domain
        reach = cfg.proposal_reach
        spread = 1.0 if reach is None else reach.speed_spread
        if goal is not None:      # the agent speaks the paper's domain; this cycle may not
            goal = domain.map_proposal(goal)
            if problem.max_proposal_speed is not None:
                goal = clamp_proposal_speed(goal, problem.max_proposal_speed, domain)
            if reach is not None:   # after the corner bound: a car above it slows
                # towards it no faster than the reach's deceleration
                goal = within_reach(goal, problem.ego.d, problem.ego.s_dot, reach, domain,
                                    ego_d_dot=problem.ego.d_dot, ego_d_ddot=problem.ego.d_ddot,
                                    kappa_dot_max=cfg.vehicle.kappa_dot_max)
        layer = None
        if kind == "adaptive":
            # its own widening reaches +-4.5 m/s by its last ring; spread, its first rings
            # jumped further than needed (RLA 101 of 140 against 106; docs/commonroad.md)
            ev, chosen, traj, foot, layer = self._widen(problem, setting, goal, timer,
                                                        obs_table)
            goals = ev.goals
        else:
            grid = domain if kind != "uniform" else self._reachable(domain, problem)
            goals = np.asarray(sample_goals(setting, goal, rng, grid, problem.desired_speed,
                                            spread), dtype=float)
            ev = self.evaluate(problem, goals, timer, obs_table)
            chosen, traj, foot = self._select(problem, ev, timer, obs_table)
        primary = ev
        counts = checks.class_counts(ev.classes)
        fallback, fb_n, fb_feasible = "none", 0, 0
        if chosen is None and cfg.fallback_setting and setting != cfg.fallback_setting:
            # the setting's own domain first, then the problem's second one (if any)
            for fb_domain in (domain, problem.fallback_domain):
                if fb_domain is None:
                    continue
                fb_goals = np.asarray(uniform_goals(parse_setting(cfg.fallback_setting).size,
                                                    self._reachable(fb_domain, problem),
                                                    problem.desired_speed), float)
                fb = self.evaluate(problem, fb_goals, timer, obs_table)
                fb_chosen, fb_traj, fb_foot = self._select(problem, fb, timer, obs_table)
                fallback, fb_n = "uniform", fb_n + int(fb_goals.shape[0])
                fb_feasible += int(fb.feasible().size)
                if fb_chosen is not None:
                    ev, chosen, traj, foot = fb, fb_chosen, fb_traj, fb_foot
                    break
        if chosen is None:
            fallback = "brake"
            ego = problem.ego
            tau = float(np.clip(ego.s_dot / cfg.brake_deceleration, 0.3, cfg.horizon))
            ev = self.evaluate(problem, np.array([[ego.d, 0.0, tau]]), timer, obs_table,
                               screen_all=True)
            chosen = 0
            traj = trajectory(problem.path, ego.as_tuple(), ev.goals[0], self.t)
            foot = self._footprint(traj)
        t0 = time.perf_counter()
        dist = trajectory_obstacle_distance(foot[0], obs_table, cfg.vehicle, heading=foot[1])
        timer["select"] = timer.get("select", 0.0) + (time.perf_counter() - t0) * 1e3
        timer["total"] = (time.perf_counter() - start) * 1e3
        cls = int(ev.classes[chosen])
        stats = CycleStats(
            setting=setting, candidates=int(goals.shape[0]), counts=counts,
            chosen_goal=[float(v) for v in ev.goals[chosen]],
            chosen_class=CANDIDATE_CLASSES[cls],
            chosen_cost={**{k: float(ev.terms[k][chosen]) for k in TERMS},
                         "total": float(ev.cost[chosen])},
            fallback=fallback, fallback_candidates=fb_n, fallback_feasible=fb_feasible,
            min_obstacle_distance=dist,
            fcl_verified=(fallback != "brake") if cfg.verify_with_fcl else None,
            runtime_ms={k: round(v, 4) for k, v in timer.items()}, layer=layer)
        # copies: the next cycle writes its candidates over these buffers
        xy = (primary.candidate_states(X), primary.candidate_states(Y)) if keep_candidates \
            else None
        return PlanResult(trajectory=traj, stats=stats, goals=primary.goals,
                          classes=primary.classes, candidate_xy=xy)
