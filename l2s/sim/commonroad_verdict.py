"""CommonRoad's own verdict on a run: goal, collision, road boundary, solution validity.

l2s never re-implements these rules. Per step (while the episode drives) and for the whole
run (afterwards) it asks commonroad-io's `GoalRegion.is_reached`, the drivability checker's
collision checker and its road-boundary checker (the same triangulated boundary that
`valid_solution` builds), and finally `valid_solution` on the exported KS solution. So an
episode that ends as `success` is one CommonRoad calls reached, a `collision` one it calls a
collision, and so on; `verdict` recomputes everything on the executed states as a check.

States are the episode's log rows (vehicle centre x, y, heading psi, speed v, steering angle
`delta` where the KS model executed them); episode step k is CommonRoad time step
`initial_time_step + k`.
"""
from __future__ import annotations

import gc
import os
import warnings
from functools import lru_cache

from l2s.core.vehicle import Vehicle
from l2s.sim import commonroad_solution as crs
from l2s.sim.metrics import cr_success
from l2s.sim.scenario import CommonRoadSource

VERDICT_KEYS = ("cr_goal_reached", "cr_collision", "cr_offroad", "cr_solution_valid")


@lru_cache(maxsize=1)
def _quiet_import():
    """commonroad_dc prints deprecation noise on import; keep the CLI's output clean. Once:
    the per-step checks call it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import commonroad_dc.pycrcc as pycrcc
        from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import (
            create_collision_checker, create_collision_object)
        from commonroad_dc.feasibility import solution_checker
    return pycrcc, create_collision_checker, create_collision_object, solution_checker


class CommonRoadJudge:
    """Asks CommonRoad about one run of one planning problem; the checkers are built once,
    on first use (the road boundary costs ~0.1-0.2 s on a Lohmar-sized map)."""

    def __init__(self, source: CommonRoadSource, vehicle: Vehicle):
        self.source = source
        self.length, self.width = float(vehicle.length), float(vehicle.width)
        self.wheelbase = float(vehicle.wheelbase)
        self._obstacles = None
        self._road = None

    # ------------------------------------------------------------------ states
    def state(self, step: int, row: dict):
        """The KS state CommonRoad judges (the one the solution file carries)."""
        return crs.ks_state(row, self.source.initial_time_step + step, self.wheelbase)

    def _box(self, row: dict):
        pycrcc = _quiet_import()[0]
        return pycrcc.RectOBB(0.5 * self.length, 0.5 * self.width, float(row["psi"]),
                              float(row["x"]), float(row["y"]))

    @property
    def obstacles(self):
        if self._obstacles is None:
            _, create_checker, _, _ = _quiet_import()
            self._obstacles = create_checker(self.source.scenario)
        return self._obstacles

    @property
    def road(self):
        if self._road is None:
            checker = _quiet_import()[3]
            self._road = checker._construct_boundary_checker(self.source.scenario)
        return self._road

    # ---------------------------------------------------------------- per step
    def goal_reached(self, step: int, row: dict) -> bool:
        return bool(self.source.problem.goal.is_reached(self.state(step, row)))

    def collides(self, step: int, row: dict) -> bool:
        t = int(self.source.initial_time_step + step)
        return bool(self.obstacles.time_slice(t).collide(self._box(row)))

    def off_road(self, step: int, row: dict) -> bool:
        return bool(self.road.collide(self._box(row)))

    # ------------------------------------------------------------- whole run
    def trajectory(self, rows: list[dict]):
        from commonroad.scenario.trajectory import Trajectory

        states = [self.state(k, r) for k, r in enumerate(rows)]
        return Trajectory(int(self.source.initial_time_step), states)

    def verdict(self, rows: list[dict]) -> dict:
        """CommonRoad's verdict on the executed states: goal (and the first step reaching it),
        obstacle collision, road-boundary collision; `cr_solution_valid` stays None until
        `check_solution` has been asked."""
        from commonroad.geometry.shape import Rectangle
        from commonroad.prediction.prediction import TrajectoryPrediction

        create_object = _quiet_import()[2]
        traj = self.trajectory(rows)
        goal = self.source.problem.goal
        reached = [bool(goal.is_reached(s)) for s in traj.state_list]
        ego = create_object(TrajectoryPrediction(traj, Rectangle(self.length, self.width)))
        out = {"cr_goal_reached": any(reached),
               "cr_goal_step": (int(self.source.initial_time_step + reached.index(True))
                                if any(reached) else None),
               "cr_collision": bool(self.obstacles.collide(ego)),
               "cr_offroad": bool(self.road.collide(ego)),
               "cr_solution_valid": None, "cr_solution_reason": None}
        del ego
        return out

    def check_solution(self, solution) -> dict:
        """`valid_solution` on a commonroad `Solution` for the driven planning problem (the
        checker wants every problem of the set solved, so it gets a set of that one); it
        raises for each failed rule, and the reason keeps its words."""
        from commonroad.planning.planning_problem import PlanningProblemSet

        checker = _quiet_import()[3]
        pps = PlanningProblemSet([self.source.problem])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ok, _ = checker.valid_solution(self.source.scenario, pps, solution)
        except Exception as exc:  # noqa: BLE001 - the checker raises for each failed rule
            return {"cr_solution_valid": False,
                    "cr_solution_reason": f"{type(exc).__name__}: {exc}"[:300]}
        return {"cr_solution_valid": bool(ok),
                "cr_solution_reason": None if ok else
                "infeasible: the KS model cannot reproduce the trajectory within tolerance"}

    def close(self) -> None:
        """Drop the compiled checkers now (nanobind reports objects alive at exit)."""
        self._obstacles = self._road = None
        gc.collect()


def solution_file_name(ep) -> str:
    """`<file>_pp<planning problem id>_solution.xml`: one per file and planning problem."""
    stem = os.path.splitext(os.path.basename(str(ep.scenario.meta.get("file")
                                                 or ep.scenario.name)))[0]
    return f"{stem}_pp{int(ep.scenario.commonroad.problem_id)}_solution.xml"


def commonroad_fields(ep, solutions_dir: str | None = None) -> dict:
    """CommonRoad's verdict on a driven CommonRoad file (`cr_*` fields) and its planning
    problem; for a CommonRoad success also the solution checker's word on the exported
    solution (written to `solutions_dir` when given). `ep` is a finished Episode."""
    src = ep.scenario.commonroad
    out = {"file": ep.scenario.meta.get("file"), "planning_problem": int(src.problem_id)}
    verdict = ep.judge.verdict(ep.ego_log)
    if cr_success(verdict):
        solution = crs.solution_object(ep)
        verdict.update(ep.judge.check_solution(solution))
        if solutions_dir:
            os.makedirs(solutions_dir, exist_ok=True)
            out["solution_file"] = crs.write_solution(
                solution, os.path.join(solutions_dir, solution_file_name(ep)))
    ep.judge.close()
    out.update(verdict)
    return out
