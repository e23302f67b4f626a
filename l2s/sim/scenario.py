"""The scenario model shared by generated suites and CommonRoad imports.

A scenario is: lanes (polygons with centrelines, for drawing, export and the lanelet
observation), the reference path Gamma (polyline from the ego's start to the goal, possibly
changing lanes), the drivable area as lateral bounds along Gamma, obstacles with a footprint
and a trajectory sampled on the scenario's time grid (ground truth = prediction), the ego's
initial state, a goal region (an s-interval and d-interval on Gamma plus a time window) and
a time limit. Everything the closed loop needs per step is precomputed here once: Gamma
and the drivable bounds, and obstacle tables that run past the time limit by the planner's
horizon (the episode asks for its planner's; the tables grow when a longer one asks).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.ops import unary_union

from l2s.core.geometry import ReferencePath, RoadBounds, reference_path
from l2s.sim.speed_rule import SpeedRule


DEFAULT_HORIZON = 3.0      # s, PlannerConfig's default (this module imports no planner)
STATIC_LAST_STEP = 2 ** 62  # a static obstacle never leaves


class ScenarioError(ValueError):
    """A scenario l2s cannot use; the message names the source and the reason."""


def gamma_path(name: str, reference: np.ndarray) -> ReferencePath:
    """Gamma from the scenario's reference polyline; a ScenarioError names the scenario."""
    try:
        return reference_path(reference)
    except ValueError as exc:
        raise ScenarioError(f"{name}: reference path: {exc}") from None


@dataclass(frozen=True)
class Lane:
    """One lanelet: centre, left and right boundary polylines (M, 2), all same direction."""

    id: int
    center: np.ndarray
    left: np.ndarray
    right: np.ndarray
    successors: tuple[int, ...] = ()
    left_neighbour: int | None = None
    right_neighbour: int | None = None

    def polygon(self) -> Polygon:
        return Polygon(np.vstack([self.right, self.left[::-1]])).buffer(0)


@dataclass(frozen=True)
class Obstacle:
    """A vehicle box with its trajectory on the scenario grid t_k = k * dt.

    poses: (n, 3) x, y, psi; speed: (n,). Before `first_step` and after the last sample the
    obstacle is absent (CommonRoad obstacles enter and leave); `present` says when it is in.
    A `static` obstacle has one pose (and speed 0) and is present at every step: it is kept
    once, not as a table of identical rows (a CommonRoad file may hold thousands).
    """

    id: int
    length: float
    width: float
    poses: np.ndarray
    speed: np.ndarray
    first_step: int = 0
    kind: str = "car"
    static: bool = False

    @property
    def last_step(self) -> int:
        return STATIC_LAST_STEP if self.static else self.first_step + self.poses.shape[0] - 1


@dataclass(frozen=True)
class Goal:
    """Goal region on Gamma: s in [s_lo, s_hi], d in [d_lo, d_hi], time in [t_lo, t_hi]."""

    s_lo: float
    s_hi: float
    d_lo: float
    d_hi: float
    t_lo: float
    t_hi: float

    def reached(self, s: float, d: float, t: float) -> bool:
        return (self.s_lo <= s <= self.s_hi and self.d_lo <= d <= self.d_hi
                and self.t_lo - 1e-9 <= t <= self.t_hi + 1e-9)


@dataclass(frozen=True)
class EgoStart:
    x: float
    y: float
    psi: float
    v: float
    a: float = 0.0


@dataclass
class CommonRoadSource:
    """The commonroad-io objects a scenario was imported from, kept so that CommonRoad's own
    code judges the run (goal test, collision checker, road boundary, solution checker).

    Episode step k is CommonRoad time step `initial_time_step + k`."""

    scenario: object                 # commonroad.scenario.scenario.Scenario
    problems: object                 # commonroad.planning.planning_problem.PlanningProblemSet
    problem_id: int
    initial_time_step: int = 0

    @property
    def problem(self):
        return self.problems.planning_problem_dict[self.problem_id]


@dataclass
class Scenario:
    name: str
    lanes: list[Lane]
    reference: np.ndarray                 # Gamma as a polyline (M, 2)
    obstacles: list[Obstacle]
    ego: EgoStart
    goal: Goal
    time_limit: float
    dt: float = 0.1
    desired_speed: float = 12.0
    meta: dict = field(default_factory=dict)
    speed_rule: SpeedRule | None = None   # CommonRoad imports: desired speed from the goal
    commonroad: CommonRoadSource | None = field(default=None, compare=False, repr=False)
    # ^ set for CommonRoad imports only
    # derived (filled by `prepare`; a builder that already has Gamma may pass `path`)
    path: ReferencePath | None = None
    road: RoadBounds | None = None
    steps: int = 0
    _n: int = field(default=0, init=False, repr=False, compare=False)   # table length (steps)

    # ------------------------------------------------------------- prepare
    def prepare(self, horizon: float = DEFAULT_HORIZON, tables: bool = True) -> "Scenario":
        """Build Gamma and the drivable bounds (once) and the obstacle tables for the time
        limit plus `horizon`. Tables only grow: a longer horizon rebuilds them, a shorter one
        keeps them, and the rows a shorter horizon reads are the same either way.
        `tables=False`: everything but the tables (the gateway checks an upload that way;
        the simulator builds them when it drives it)."""
        if self.path is None:
            self.path = gamma_path(self.name, self.reference)
        if self.road is None:
            self.road = drivable_bounds(self.path, [ln.polygon() for ln in self.lanes])
        self.steps = int(round(self.time_limit / self.dt))
        n = self.steps + int(round(horizon / self.dt)) + 1
        if tables and self._n < n:
            self._build_tables(n)
        return self

    def _build_tables(self, n: int) -> None:
        """Poses, presence and speed of every moving obstacle on steps 0..n-1 (absent ones
        parked); static obstacles are one pose each (`_static_poses`), never a table."""
        static = np.array([o.static for o in self.obstacles], bool)
        self._dyn_idx, self._stat_idx = np.flatnonzero(~static), np.flatnonzero(static)
        dyn = [self.obstacles[i] for i in self._dyn_idx]
        k = len(dyn)
        self._dyn_poses = np.zeros((k, n, 3))
        self._dyn_present = np.zeros((k, n), dtype=bool)
        self._dyn_speed = np.zeros((k, n))
        self._static_poses = np.array([self.obstacles[i].poses[0] for i in self._stat_idx],
                                      float).reshape(-1, 3)
        self._dims = np.array([[o.length, o.width] for o in self.obstacles]).reshape(-1, 2)
        for i, ob in enumerate(dyn):
            lo = min(max(ob.first_step, 0), n)
            hi = min(ob.last_step + 1, n)
            if hi > lo:
                src = slice(lo - ob.first_step, hi - ob.first_step)
                self._dyn_poses[i, lo:hi] = ob.poses[src]
                self._dyn_speed[i, lo:hi] = ob.speed[src]
                self._dyn_present[i, lo:hi] = True
            # absent obstacles are parked far away so no check ever sees them
            self._dyn_poses[i, ~self._dyn_present[i]] = (1e6, 1e6, 0.0)
        self._dyn_poses[..., 2] = np.unwrap(self._dyn_poses[..., 2], axis=1)
        self._n = n

    @property
    def obstacle_dims(self) -> np.ndarray:
        return self._dims

    def _merge(self, dyn: np.ndarray, static, fill=None) -> np.ndarray:
        """Rows of every obstacle in scenario order from the moving ones' rows and a value
        per static one (broadcast along the remaining axes)."""
        if not self._stat_idx.size:
            return dyn
        out = np.empty((len(self.obstacles),) + dyn.shape[1:], dyn.dtype)
        out[self._dyn_idx] = dyn
        out[self._stat_idx] = static if fill is None else fill
        return out

    @property
    def _poses(self) -> np.ndarray:
        """(K, n, 3) poses of every obstacle at every step (static ones repeated: built on
        demand; the episode reads windows and steps instead)."""
        return self._merge(self._dyn_poses, self._static_poses[:, None, :])

    @property
    def _present(self) -> np.ndarray:
        return self._merge(self._dyn_present, True)

    def obstacle_window(self, step: int, length: int) -> tuple[np.ndarray, np.ndarray]:
        """Poses (K, length, 3) from `step` on (the planner's prediction) and presence."""
        idx = np.minimum(np.arange(step, step + length), self._n - 1)
        return (self._merge(self._dyn_poses[:, idx], self._static_poses[:, None, :]),
                self._merge(self._dyn_present[:, idx], True))

    def obstacle_state(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        step = min(step, self._n - 1)
        return (self._merge(self._dyn_poses[:, step], self._static_poses),
                self._merge(self._dyn_speed[:, step], 0.0),
                self._merge(self._dyn_present[:, step], True))


def drivable_bounds(path: ReferencePath, polygons: list[Polygon], spacing: float = 1.0,
                    reach: float = 15.0) -> RoadBounds:
    """Lateral bounds of the drivable area along Gamma's normals.

    The drivable area is the union of the lane polygons; at each sample s the normal line
    through Gamma is intersected with it and the piece containing (or nearest to) Gamma
    gives [d_right(s), d_left(s)]. Samples where Gamma is off the road get a zero-width
    interval at d = 0, so any footprint there is a boundary violation.
    """
    area = unary_union(polygons) if polygons else None
    if area is None or area.is_empty:
        raise ScenarioError("drivable area is empty (no lanes)")
    s = np.arange(path.s_min, path.s_max + 1e-9, spacing)
    fr = path.frame_at(s)
    nx, ny = -fr["sin"], fr["cos"]
    starts = np.column_stack([fr["x"] - reach * nx, fr["y"] - reach * ny])
    ends = np.column_stack([fr["x"] + reach * nx, fr["y"] + reach * ny])
    lines = shapely.linestrings(np.stack([starts, ends], axis=1))
    shapely.prepare(area)
    cuts = shapely.intersection(lines, area)
    left = np.zeros_like(s)
    right = np.zeros_like(s)
    for k, geom in enumerate(cuts):
        pieces = [] if geom.is_empty else (
            list(geom.geoms) if hasattr(geom, "geoms") else [geom])
        best = None
        for piece in pieces:
            if not isinstance(piece, LineString) or piece.length == 0:
                continue
            coords = np.asarray(piece.coords)
            t = (coords - starts[k]) @ np.array([nx[k], ny[k]]) - reach
            lo, hi = float(t.min()), float(t.max())
            dist = 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))
            if best is None or dist < best[0]:
                best = (dist, lo, hi)
        if best is not None and best[0] < 0.5:
            right[k], left[k] = best[1], best[2]
    # resample onto the path grid
    return RoadBounds(np.interp(path.s, s, left), np.interp(path.s, s, right))
