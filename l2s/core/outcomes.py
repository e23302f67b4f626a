"""The names results are counted under: each candidate's class and each episode's outcome.

The planner classifies, the simulator ends episodes, and the evaluation tables, plots, the
gateway and the wire schemas (`proto/schemas`) count them; one definition keeps them in step.

Candidate classes: feasible, then the checks in the order they run (the first failing one
names the class; docs/planner.md, "Checks and the decisions behind them"). A class's code is
its index; the planner stores one int8 code per candidate.
Episode outcomes as `l2s.sim.episode` ends episodes (docs/simulator.md, "Stepping and
outcomes"). ERROR is a run that ended for an infrastructure reason (a peer lost, an unusable
scenario); it is counted beside them in every table.
"""
from __future__ import annotations

CANDIDATE_CLASSES = ("feasible", "invalid", "kinematic", "boundary", "obstacle")
FEASIBLE, INVALID, KINEMATIC, BOUNDARY, OBSTACLE = range(len(CANDIDATE_CLASSES))

EPISODE_OUTCOMES = ("success", "collision", "boundary", "timelimit", "planner_failure")
ERROR = "error"
