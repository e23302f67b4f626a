"""CommonRoad XML in and out (commonroad-io 2024.3).

Import: every document is first parsed with defusedxml (DTDs, entity expansion and external
entities refused) before commonroad-io sees it; then one planning problem of it (any, by id;
default the first by id) becomes an l2s Scenario (commonroad_import.py: Gamma from
commonroad-route-planner's lanelet route, the planning target from the goal states,
CommonRoad's own occupancies for the obstacles, the initial time step honoured), and the
Scenario keeps the commonroad-io objects (`Scenario.commonroad`) so CommonRoad's own code
judges the run. A file l2s cannot use raises ScenarioError naming the file and the reason.

Export: a generated scenario as CommonRoad XML (lanes cut into 20 m lanelets, obstacles with
trajectory predictions, planning problem with a polygon goal and time window) and a driven
run as a CommonRoad solution file (KS model, BMW 320i).
"""
from __future__ import annotations

import contextlib
import io
import os
import tempfile
import warnings

import defusedxml.ElementTree as SafeET
import numpy as np
from defusedxml import DefusedXmlException

from l2s.core.geometry import polyline_length, resample_polyline
from l2s.sim.scenario import Lane, Scenario, ScenarioError

EXPORT_PIECE = 20.0
MAX_XML_BYTES = 50 * 1024 * 1024


def check_xml_safe(data: bytes, name: str) -> None:
    """Refuse DTDs, entity declarations and external references; refuse broken XML."""
    if len(data) > MAX_XML_BYTES:
        raise ScenarioError(f"{name}: larger than {MAX_XML_BYTES // (1024 * 1024)} MB")
    try:
        root = SafeET.fromstring(data, forbid_dtd=True, forbid_entities=True,
                                 forbid_external=True)
    except DefusedXmlException as exc:
        raise ScenarioError(f"{name}: refused unsafe XML ({type(exc).__name__}: DTDs and "
                            "entities are not allowed)") from None
    except SafeET.ParseError as exc:
        raise ScenarioError(f"{name}: not well-formed XML ({exc})") from None
    if root.tag != "commonRoad":
        raise ScenarioError(f"{name}: not a CommonRoad document (root element <{root.tag}>)")


def load_commonroad(path: str, planning_problem: int | None = None) -> Scenario:
    """The Scenario of planning problem `planning_problem` (default: the first by id)."""
    with open(path, "rb") as fh:
        data = fh.read()
    return load_commonroad_bytes(data, os.path.basename(path), planning_problem)


def read_commonroad_bytes(data: bytes, name: str = "upload.xml"):
    """(commonroad-io Scenario, PlanningProblemSet) of a checked document."""
    check_xml_safe(data, name)
    from commonroad.common.file_reader import CommonRoadFileReader

    with tempfile.NamedTemporaryFile(suffix=".xml") as tmp:
        tmp.write(data)
        tmp.flush()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return CommonRoadFileReader(tmp.name).open()
        except Exception as exc:  # commonroad-io raises many types on bad content
            detail = str(exc).replace(tmp.name, name)     # never show the server's temp path
            raise ScenarioError(f"{name}: commonroad-io cannot read it ({type(exc).__name__}: "
                                f"{detail})") from None


def choose_problem(pps, planning_problem: int | None, name: str) -> int:
    """The id of the planning problem to drive: the one asked for, else the first by id."""
    ids = sorted(int(k) for k in pps.planning_problem_dict)
    if not ids:
        raise ScenarioError(f"{name}: no planning problem")
    if planning_problem is None:
        return ids[0]
    try:
        wanted = int(planning_problem)
    except (TypeError, ValueError):
        wanted = None
    if wanted not in ids:
        raise ScenarioError(f"{name}: no planning problem {planning_problem!r}; the file has "
                            f"planning problem(s) {ids}")
    return wanted


def load_commonroad_bytes(data: bytes, name: str = "upload.xml",
                          planning_problem: int | None = None, tables: bool = True) -> Scenario:
    """The Scenario of one planning problem of a CommonRoad document (bytes); `tables=False`
    checks everything but builds no per-step obstacle tables (the gateway's check)."""
    cr, pps = read_commonroad_bytes(data, name)
    return scenario_of(cr, pps, planning_problem, name, tables)


def scenario_of(cr, pps, planning_problem: int | None, name: str,
                tables: bool = True) -> Scenario:
    """The Scenario of one planning problem of commonroad-io objects already read."""
    from l2s.sim.commonroad_import import build_scenario

    pid = choose_problem(pps, planning_problem, name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return build_scenario(cr, pps, pid, name, tables)
    except ScenarioError:
        raise
    except Exception as exc:  # geometry of odd maps: report, never a traceback
        raise ScenarioError(f"{name}: cannot use it ({type(exc).__name__}: {exc})") from None


# ---------------------------------------------------------------------------- export
def export_commonroad(sc: Scenario, path: str) -> None:
    """Write a generated scenario as CommonRoad XML."""
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Polygon as CRPolygon, Rectangle
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType, StaticObstacle
    from commonroad.scenario.scenario import Scenario as CRScenario, ScenarioID
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    sc.prepare()
    meta = sc.meta
    sid = ScenarioID(country_id="ZAM", map_name=f"L2s{str(meta.get('suite', 'x')).capitalize()}",
                     map_id=int(meta.get("seed", 0)) + 1,
                     configuration_id=int(meta.get("index", 0)) + 1,
                     obstacle_behavior="T", prediction_id=1)
    cr = CRScenario(dt=sc.dt, scenario_id=sid)
    lanelets = _export_lanelets(sc.lanes, Lanelet)
    cr.add_objects(LaneletNetwork.create_from_lanelet_list(lanelets))
    for ob in sc.obstacles:
        shape = Rectangle(ob.length, ob.width)
        p0 = ob.poses[0]
        init = InitialState(time_step=ob.first_step, position=p0[:2].copy(), orientation=float(p0[2]),
                            velocity=float(ob.speed[0]), acceleration=0.0, yaw_rate=0.0,
                            slip_angle=0.0)
        if ob.kind == "static" or ob.static:
            cr.add_objects(StaticObstacle(ob.id, ObstacleType.PARKED_VEHICLE, shape, init))
            continue
        n = min(ob.poses.shape[0], sc.steps + 1)
        states = [CustomState(time_step=ob.first_step + k, position=ob.poses[k, :2].copy(),
                              orientation=float(ob.poses[k, 2]), velocity=float(ob.speed[k]))
                  for k in range(1, n)]
        pred = TrajectoryPrediction(Trajectory(ob.first_step + 1, states), shape)
        cr.add_objects(DynamicObstacle(ob.id, ObstacleType.CAR, shape, init, pred))
    g = sc.goal
    s = np.linspace(g.s_lo, g.s_hi, 12)
    left = np.column_stack(sc.path.to_cartesian(s, np.full_like(s, g.d_hi)))
    right = np.column_stack(sc.path.to_cartesian(s, np.full_like(s, g.d_lo)))
    goal_poly = CRPolygon(np.vstack([right, left[::-1]]))
    steps = (int(round(g.t_lo / sc.dt)), int(round(g.t_hi / sc.dt)))
    goal = GoalRegion([CustomState(position=goal_poly, time_step=Interval(*steps))])
    e = sc.ego
    init = InitialState(time_step=0, position=np.array([e.x, e.y]), orientation=e.psi,
                        velocity=e.v, acceleration=e.a, yaw_rate=0.0, slip_angle=0.0)
    pps = PlanningProblemSet([PlanningProblem(1, init, goal)])
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")   # the writer prints about the default location
        CommonRoadFileWriter(cr, pps, author="l2s", affiliation="l2s",
                             source=f"l2s generator {sc.name}", tags=set()).write_to_file(
            path, OverwriteExistingFile.ALWAYS)


def _export_lanelets(lanes: list[Lane], Lanelet) -> list:
    """Cut each lane into EXPORT_PIECE m lanelets with successor and neighbour links."""
    pieces: dict[int, list[int]] = {}
    out = []
    cut = {}
    for lane in lanes:
        n = max(int(np.ceil(polyline_length(lane.center) / EXPORT_PIECE)), 1)
        m = max(len(lane.center), 2)
        c, lft, rgt = (resample_polyline(p, (m - 1) // n * n + 1)
                       for p in (lane.center, lane.left, lane.right))
        step = (c.shape[0] - 1) // n
        cut[lane.id] = [(c[i * step:(i + 1) * step + 1], lft[i * step:(i + 1) * step + 1],
                         rgt[i * step:(i + 1) * step + 1]) for i in range(n)]
        pieces[lane.id] = [lane.id * 1000 + i + 1 for i in range(n)]
    for lane in lanes:
        ids = pieces[lane.id]
        for i, (c, lft, rgt) in enumerate(cut[lane.id]):
            left_n = pieces.get(lane.left_neighbour, [None] * len(ids))
            right_n = pieces.get(lane.right_neighbour, [None] * len(ids))
            out.append(Lanelet(
                left_vertices=lft, center_vertices=c, right_vertices=rgt, lanelet_id=ids[i],
                predecessor=[ids[i - 1]] if i else [], successor=[ids[i + 1]] if i + 1 < len(ids) else [],
                adjacent_left=left_n[i] if i < len(left_n) else None,
                adjacent_left_same_direction=True if lane.left_neighbour in pieces else None,
                adjacent_right=right_n[i] if i < len(right_n) else None,
                adjacent_right_same_direction=True if lane.right_neighbour in pieces else None))
    return out


def export_solution(episode, path: str) -> str:
    """Moved to `l2s.sim.commonroad_solution` (the executed KS states); kept for old callers."""
    from l2s.sim.commonroad_solution import export_solution as export

    return export(episode, path)
