"""What the planner needs for one cycle, independent of how a scenario is represented."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from l2s.core.action import AGENT_DOMAINS, PAPER_DOMAIN, ActionDomain
from l2s.core.geometry import ReferencePath, RoadBounds


class ProblemError(ValueError):
    """A planning problem with missing, non-finite or inconsistent fields."""


def _finite(v) -> bool:
    """A finite real number (math.isfinite: a problem is validated every cycle, and NumPy's
    scalar ufunc costs a microsecond a field); anything else (None, a string) is not."""
    try:
        return math.isfinite(v)
    except TypeError:
        return False


@dataclass(frozen=True)
class FrenetState:
    """Ego state in the curvilinear frame (time derivatives)."""

    s: float
    s_dot: float
    s_ddot: float = 0.0
    d: float = 0.0
    d_dot: float = 0.0
    d_ddot: float = 0.0

    def validate(self) -> "FrenetState":
        for name in ("s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot"):
            v = getattr(self, name)
            if not _finite(v):
                raise ProblemError(f"ego.{name} must be finite, got {v}")
        if self.s_dot < -0.01:
            raise ProblemError(f"ego.s_dot must be >= 0 (no reversing), got {self.s_dot}")
        return self

    def as_tuple(self) -> tuple[float, ...]:
        return (self.s, self.s_dot, self.s_ddot, self.d, self.d_dot, self.d_ddot)


@dataclass(frozen=True)
class Obstacles:
    """Predicted obstacle boxes on the planner's time grid.

    poses: (K, T, 3) centre x, y and heading psi at t = 0, dt, ..., horizon;
    dims: (K, 2) full length and width.
    """

    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 3)))
    dims: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def count(self) -> int:
        return int(self.poses.shape[0])

    def validate(self, steps: int) -> "Obstacles":
        p, dm = np.asarray(self.poses, float), np.asarray(self.dims, float)
        if p.shape[0] == 0:
            return self
        if p.ndim != 3 or p.shape[1:] != (steps, 3):
            raise ProblemError(f"obstacles.poses must have shape (K, {steps}, 3), got {p.shape}")
        if dm.shape != (p.shape[0], 2):
            raise ProblemError(f"obstacles.dims must have shape ({p.shape[0]}, 2), got {dm.shape}")
        fault = _obstacle_fault(np.ascontiguousarray(p), np.ascontiguousarray(dm))
        if fault == 1:
            raise ProblemError("obstacles: poses and dims must be finite")
        if fault == 2:
            raise ProblemError("obstacles.dims must be positive")
        return self


@njit(cache=True)
def _obstacle_fault(poses, dims):
    """0: finite poses and dims, the dims positive; 1: something not finite; 2: a dim <= 0
    (compiled: a problem is validated every cycle, and NumPy's reductions over the poses took
    20 us of a 0.6 ms cycle)."""
    for v in poses.ravel():
        if not np.isfinite(v):
            return 1
    for v in dims.ravel():
        if not np.isfinite(v):
            return 1
    for v in dims.ravel():
        if v <= 0.0:
            return 2
    return 0


UNBOUNDED = 1e9      # an Arrival bound that does not bind (finite, so it travels as msgpack)


@dataclass(frozen=True)
class Arrival:
    """Where, when and how fast the run ends (its goal box on Gamma; times from this cycle's
    start). A candidate's steps after the first one inside the box are not checked against
    Gamma's grid or the road edges: the run is over there. Without it, a goal just before
    the end of a map (RUS_Bicycle) could only be entered at a speed that stops before the
    map ends, below the goal's velocity interval. The car's limits and the obstacles are
    still checked over the whole horizon (checks.py says why). yaw_mid, yaw_half: the goal
    state's orientation interval (world yaw, rad) as its middle and half width; a half
    width of pi or more does not bind. Without it a plan "arrived" in ZAM_Merge-1_1's goal
    shape 0.4 rad outside its orientation interval, which CommonRoad's goal test refuses."""

    s_lo: float
    s_hi: float
    d_lo: float = -UNBOUNDED
    d_hi: float = UNBOUNDED
    t_lo: float = 0.0
    t_hi: float = UNBOUNDED
    v_lo: float = 0.0
    v_hi: float = UNBOUNDED
    yaw_mid: float = 0.0
    yaw_half: float = UNBOUNDED

    FIELDS = ("s_lo", "s_hi", "d_lo", "d_hi", "t_lo", "t_hi", "v_lo", "v_hi", "yaw_mid",
              "yaw_half")

    def validate(self) -> "Arrival":
        for name in self.FIELDS:
            v = getattr(self, name)
            if not _finite(v):
                raise ProblemError(f"arrival.{name} must be finite, got {v}")
        for lo, hi in (("s_lo", "s_hi"), ("d_lo", "d_hi"), ("t_lo", "t_hi"), ("v_lo", "v_hi")):
            if getattr(self, lo) > getattr(self, hi):
                raise ProblemError(f"arrival.{lo} must be <= arrival.{hi}, got "
                                   f"{getattr(self, lo)} > {getattr(self, hi)}")
        if self.yaw_half < 0.0:
            raise ProblemError(f"arrival.yaw_half must be >= 0, got {self.yaw_half}")
        return self

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in self.FIELDS], float)

    @classmethod
    def from_array(cls, a) -> "Arrival":
        a = np.asarray(a, float).reshape(-1)
        if a.shape != (len(cls.FIELDS),):
            raise ProblemError(f"arrival must have {len(cls.FIELDS)} values "
                               f"({', '.join(cls.FIELDS)}), got {a.shape[0]}")
        return cls(*(float(v) for v in a)).validate()


NO_ARRIVAL = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])   # empty: never arrives


@dataclass(frozen=True)
class PlanningProblem:
    path: ReferencePath
    road: RoadBounds
    ego: FrenetState
    obstacles: Obstacles = field(default_factory=Obstacles)
    desired_speed: float = 10.0
    # the scenario's bound on an RL proposal's target speed (None: the action domain's own);
    # CommonRoad runs set it from their corner caps (ks_model.proposal_speed_caps)
    max_proposal_speed: float | None = None
    # the goal states this cycle samples from (CommonRoad runs: l2s.sim.envelope); the
    # paper's fixed domain by default
    domain: ActionDomain = PAPER_DOMAIN
    # where the run ends (CommonRoad runs: the goal box); None: checked to the horizon
    arrival: Arrival | None = None
    # a second domain the uniform fallback samples when `domain` has nothing feasible
    # (CommonRoad runs of the RL settings: the scene's); None: no second try
    fallback_domain: ActionDomain | None = None

    def validate(self, steps: int) -> "PlanningProblem":
        self.ego.validate()
        self.obstacles.validate(steps)
        if not (_finite(self.desired_speed) and self.desired_speed >= 0):
            raise ProblemError(f"desired_speed must be finite and >= 0, got {self.desired_speed}")
        mps = self.max_proposal_speed
        if mps is not None and not (_finite(mps) and mps >= 0):
            raise ProblemError(f"max_proposal_speed must be finite and >= 0, got {mps}")
        if self.arrival is not None:
            if not isinstance(self.arrival, Arrival):
                raise ProblemError(f"arrival must be an Arrival, got {type(self.arrival).__name__}")
            self.arrival.validate()
        if not isinstance(self.domain, ActionDomain):
            raise ProblemError(f"domain must be an ActionDomain, got {type(self.domain).__name__}")
        if self.fallback_domain is not None and not isinstance(self.fallback_domain,
                                                                ActionDomain):
            raise ProblemError("fallback_domain must be an ActionDomain, got "
                               f"{type(self.fallback_domain).__name__}")
        if self.road.d_left.shape != self.path.s.shape:
            raise ProblemError("road bounds must be sampled on the path's grid")
        return self

    def for_agent(self, agent_domain: str) -> "PlanningProblem":
        """The problem as an agent of `agent_domain` plans it. A problem is built for an
        agent of the paper's domain (its proposal there, the scene's domain a second
        fallback); an agent trained in the scene's domain ("scene") proposes in that second
        domain, which then is the only one. The simulator and `l2s eval` build the first, and
        the world model's goal message says which agent answers, so both plan alike."""
        if agent_domain not in AGENT_DOMAINS:
            raise ProblemError(f"agent_domain must be one of {AGENT_DOMAINS}, "
                               f"got {agent_domain!r}")
        if agent_domain == "paper" or self.fallback_domain is None:
            return self
        return replace(self, domain=self.fallback_domain, fallback_domain=None)
