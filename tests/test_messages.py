"""Every builder in l2s.net.messages produces a message its proto/ schema accepts, and every
reader accepts what the builders produce and names the field it refuses."""
import numpy as np
import pytest
from test_proto import validator

from l2s.net import messages, wire
from l2s.planner.config import PlannerConfig

RUN = "0123456789abcdef0123456789abcdef"
TRAJ = {k: np.linspace(0.0, 3.0, 31) for k in ("t", "s", "s_dot", "d", "x", "y", "psi", "v")}
STATS = {"setting": "B125", "candidates": 125, "counts": {"feasible": 3},
         "chosen_goal": [0.0, 8.0, 2.0], "fallback": "none", "min_obstacle_distance": None, "runtime_ms": {"total": 0.4}}
BODY = dict(run_id=RUN, simulator="sim0", planner="plan0", setting="B125", scenario="test-0-0001",
            outcome="success", reason="", summary={"outcome": "success"}, cycles=[STATS],
            trajectory={"t": np.arange(3.0), "x": np.zeros(3)}, started_at=1.0, finished_at=2.0)
OBS = {"ego": np.zeros(8, np.float32), "obstacles": np.zeros((4, 9), np.float32),
       "obstacles_mask": np.ones(4, bool), "lanelets": np.zeros((3, 5), np.float32),
       "lanelets_mask": np.ones(3, bool)}

# every builder with the arguments of a typical message, and of its other forms
CASES = {
    "start": [dict(run_id=RUN, setting="B125", replan_steps=2,
                   scenario=messages.generated_scenario(suite="test", seed=0, index=4)),
              dict(run_id=RUN, setting="RL2",
                   scenario=messages.commonroad_scenario(xml="<commonRoad/>", name="x.xml"))],
    "start_reply": [dict(run_id=RUN, accepted=True),
                    dict(run_id=RUN, accepted=False, busy=True, error="simulator at capacity")],
    "scene": [dict(run_id=RUN, setting="B125", scenario="test-0-0001", simulator="sim0",
                   planner="plan0", dt=0.1, time_limit=25.0,
                   reference=np.stack([np.arange(10.0), np.zeros(10)], 1),
                   road_left=np.full(46, 3.5), road_right=np.full(46, -3.5),
                   goal=dict(zip(messages.GOAL_KEYS, (100.0, 120.0, -1.75, 1.75, 0, 25))),
                   lanes=[{"id": 7, "center": np.zeros((5, 2)), "left": np.ones((5, 2)),
                           "right": -np.ones((5, 2))}],
                   obstacles=[{"id": np.int64(100), "length": 4.5, "width": 1.8}],
                   ego_start={"x": 5.0, "y": 0.0, "psi": 0.0, "v": np.float32(9.0)},
                   planner_seed=42)],
    "observation": [dict(run_id=RUN, cycle=0, t=0, setting="RL2", simulator="sim0",
                         planner="plan0", reward=0.0, ego_frenet=(5.0, 9.0, 0.0, 0.1, 0.0, 0.0),
                         desired_speed=11.0, poses=np.zeros((2, 31, 3)), dims=np.ones((2, 2)),
                         obs=OBS, sent_at=1.0)],
    "goal": [dict(run_id=RUN, cycle=3, planner="plan0", goal=[0.5, 11.0, 1.5],
                  checkpoint="000000000000", batch=1, inference_ms=0.5),
             dict(run_id=RUN, cycle=3, planner="plan0", goal=np.array([0.5, 11.0, 1.5]),
                  checkpoint="abc", batch=8, inference_ms=1.2, received_at=1.0, sent_at=1.1),
             # an agent trained on real files proposes in the scene's domain
             dict(run_id=RUN, cycle=3, planner="plan0", goal=[0.5, 11.0, 1.5],
                  checkpoint="abc", batch=1, inference_ms=0.5, agent_domain="scene")],
    "plan": [dict(run_id=RUN, cycle=3, planner="plan0", trajectory=TRAJ, stats=STATS,
                  timing={"observation_received_at": 1.0, "sent_at": 1.01}),
             dict(run_id=RUN, cycle=3, planner="plan0", error="no goal from world_model")],
    "candidates": [dict(run_id=RUN, cycle=3, planner="plan0", setting="RL1", origin=(10.0, -2.0),
                        xy=np.random.default_rng(0).uniform(-30, 60, (27, 7, 2)),
                        classes=np.arange(27) % 5, chosen=np.zeros((7, 2)), proposal=0),
                   dict(run_id=RUN, cycle=0, planner="plan0", setting="B1", origin=(0.0, 0.0),
                        xy=np.zeros((1, 7, 2)), classes=[0], chosen=np.zeros((7, 2)),
                        fallback="uniform")],
    "result": [BODY, {**BODY, "outcome": "error", "reason": "scenario: bad", "cycles": [],
                      "trajectory": {}}],
    "results": [dict(simulator="sim0", results=[messages.result_body(**BODY)]),
                dict(simulator="sim0", results=[], held=[RUN])],
    "ack": [dict(run_ids=[RUN]), dict(run_ids=[])],
    "ack_reply": [dict(acked=1)],
}
# a run whose planner config is not the default (CommonRoad: the KS planning vehicle)
CASES["scene"].append({**CASES["scene"][0], "planner_config": PlannerConfig().to_dict()})
CASES["scene"].append({**CASES["scene"][0], "keep_candidates": True})
CASES["start"].append({**CASES["start"][0], "keep_candidates": True})
# a CommonRoad cycle's own action domain (l2s.sim.envelope)
CASES["observation"].append({**CASES["observation"][0], "max_proposal_speed": 6.0,
                             "action_domain": [[-0.4, 0.0, 0.3], [2.6, 37.5, 3.0]],
                             "arrival": [40.0, 50.0, -1.5, 1.5, 2.0, 3.1, 5.0, 15.0, -0.2, 0.1],
                             "fallback_domain": [[-0.4, 0.0, 0.3], [2.6, 37.5, 1.5]]})
BUILT = [(name, i) for name, forms in CASES.items() for i in range(len(forms))]


def build(name: str, i: int = 0) -> dict:
    return wire.decode(messages.BUILDERS[name](**CASES[name][i]), name)


def test_there_is_one_builder_per_message_type():
    assert set(messages.BUILDERS) == set(wire.MESSAGE_TYPES)
    assert set(CASES) == set(wire.MESSAGE_TYPES)


@pytest.mark.parametrize("name, i", BUILT)
def test_each_builders_output_validates_against_its_schema(name, i):
    validator(name).validate(wire.to_jsonable(build(name, i)))


def test_optional_fields_left_at_none_are_not_sent():
    assert "timing" not in build("plan", 1) and "timing" in build("plan", 0)
    assert "sent_at" not in build("goal", 0) and build("goal", 1)["sent_at"] == 1.1
    assert "agent_domain" not in build("goal", 0) and build("goal", 2)["agent_domain"] == "scene"
    assert "agent_domain" not in wire.decode(messages.goal(**{**CASES["goal"][2],
                                                              "agent_domain": "paper"}), "goal")
    assert "held" not in build("results", 0) and build("results", 1)["held"] == [RUN]
    assert "keep_candidates" not in build("start", 0) and build("start", 2)["keep_candidates"]
    assert "keep_candidates" not in build("scene", 0) and build("scene", 2)["keep_candidates"]
    assert "proposal" not in build("candidates", 1) and build("candidates", 0)["proposal"] == 0


def test_candidate_poses_travel_as_decimetres_and_come_back_in_metres():
    """int16 decimetres from the origin: 4 bytes a pose, within 5 cm of the planner's."""
    xy = CASES["candidates"][0]["xy"]
    msg = build("candidates", 0)
    assert msg["xy"].dtype == np.dtype("<i2") and msg["classes"].dtype == np.uint8
    assert np.abs(messages.candidate_metres(msg) - xy).max() <= 0.05 + 1e-9
    raw = messages.candidates(**CASES["candidates"][0])
    assert len(raw) < 27 * 7 * 4 + 400          # the poses and little else


def test_a_failed_plan_carries_its_error_and_no_trajectory():
    msg = build("plan", 1)
    assert msg["ok"] is False and msg["error"] == "no goal from world_model"
    assert msg["trajectory"] == {} and msg["stats"] == {}
    with pytest.raises(ValueError, match="trajectory"):
        messages.plan(run_id=RUN, cycle=0, planner="p")


def test_a_commonroad_scenario_travels_as_binary_xml():
    spec = build("start", 1)["scenario"]
    assert spec == {"kind": "commonroad", "xml": b"<commonRoad/>", "name": "x.xml"}
    assert messages.commonroad_scenario(xml=b"<a/>")["name"] == messages.UPLOAD_NAME


READERS = [
    (messages.read_start, "start", 0), (messages.read_start_reply, "start_reply", 1),
    (messages.read_scene, "scene", 0), (messages.read_observation, "observation", 0),
    (messages.read_observation, "observation", 1),
    (messages.read_goal, "goal", 1), (messages.read_plan, "plan", 0),
    (messages.read_plan, "plan", 1), (messages.read_result, "result", 0),
    (messages.read_results, "results", 1), (messages.read_ack, "ack", 0),
    (messages.read_candidates, "candidates", 0), (messages.read_candidates, "candidates", 1),
]


@pytest.mark.parametrize("reader, name, i", READERS)
def test_readers_accept_what_the_builders_build(reader, name, i):
    reader(build(name, i))


def test_the_world_models_reader_accepts_the_builders_observation():
    shapes = {k: v.shape for k, v in OBS.items()}
    messages.read_observation_features(build("observation"), shapes)


@pytest.mark.parametrize("reader, name, change, field", [
    (messages.read_start, "start", {"run_id": ""}, "start.run_id"),
    (messages.read_start, "start", {"scenario": None}, "start.scenario"),
    (messages.read_start, "ack", {}, "start query"),
    (messages.read_start_reply, "start_reply", {"accepted": "yes"}, "start_reply.accepted"),
    (messages.read_scene, "scene", {"reference": np.zeros(10)}, "scene.reference has shape"),
    (messages.read_scene, "scene", {"road_left": None}, "scene.road_left"),
    (messages.read_scene, "scene", {"planner_seed": -1}, "scene.planner_seed"),
    (messages.read_scene, "scene", {"planner_config": [1]}, "scene.planner_config"),
    (messages.read_observation, "observation", {"cycle": "0"}, "observation.cycle"),
    (messages.read_observation, "observation", {"ego_frenet": np.zeros(5)},
     "observation.ego_frenet has shape"),
    (messages.read_observation, "observation", {"predictions": {"poses": np.zeros((0, 31, 3))}},
     "observation.predictions.dims"),
    (messages.read_observation, "observation", {"desired_speed": True},
     "observation.desired_speed"),
    (messages.read_observation, "observation", {"action_domain": np.zeros(6)},
     "observation.action_domain has shape"),
    (messages.read_observation, "observation", {"arrival": np.zeros(7)},
     "observation.arrival has shape"),
    (messages.read_observation, "observation", {"fallback_domain": np.zeros(3)},
     "observation.fallback_domain has shape"),
    (messages.read_goal, "goal", {"goal": np.zeros(2)}, "goal.goal has shape"),
    (messages.read_goal, "goal", {"planner": None}, "goal.planner"),
    (messages.read_goal, "goal", {"agent_domain": "lane"}, "goal.agent_domain must be one of"),
    (messages.read_plan, "plan", {"ok": 1}, "plan.ok"),
    (messages.read_plan, "plan", {"trajectory": {"x": "a"}}, "plan.trajectory.x"),
    (messages.read_plan, "plan", {"stats": None}, "plan.stats"),
    (messages.read_result, "result", {"run_id": 5}, "result.run_id"),
    (messages.read_results, "results", {"results": [1]}, "results.results"),
    (messages.read_results, "results", {"held": "r1"}, "results.held"),
    (messages.read_ack, "ack", {"run_ids": "r1"}, "ack.run_ids"),
    (messages.read_candidates, "candidates", {"classes": np.zeros(3, np.uint8)},
     "candidates.classes has shape"),
    (messages.read_candidates, "candidates", {"classes": np.full(27, 9, np.uint8)},
     "candidates.classes must be codes"),
    (messages.read_candidates, "candidates", {"xy": np.zeros((27, 7), np.int16)},
     "candidates.xy has shape"),
    (messages.read_candidates, "candidates", {"proposal": 99}, "candidates.proposal"),
])
def test_readers_name_the_field_they_refuse(reader, name, change, field):
    msg = build(name)
    for key, value in change.items():
        if value is None:
            del msg[key]
        else:
            msg[key] = value
    with pytest.raises(wire.WireError, match=field):
        reader(msg)


def test_the_world_models_reader_refuses_a_misshapen_feature():
    shapes = {k: v.shape for k, v in OBS.items()}
    msg = build("observation")
    msg["obs"]["lanelets"] = np.zeros((3, 4))
    with pytest.raises(wire.WireError, match=r"observation.obs.lanelets has shape \(3, 4\)"):
        messages.read_observation_features(msg, shapes)
    del msg["obs"]["ego"]
    with pytest.raises(wire.WireError, match="observation.obs.ego is missing"):
        messages.read_observation_features(msg, shapes)


@pytest.mark.parametrize("spec, field", [
    ({"kind": "generated", "suite": "test", "seed": "0", "index": 1}, "scenario.seed"),
    ({"kind": "generated", "suite": "test", "seed": 0}, "scenario.index is missing"),
    ({"kind": "commonroad", "xml": 5}, "scenario.xml"),
    ({"kind": "commonroad", "xml": b"<a/>", "name": 3}, "scenario.name"),
    ({"kind": "osm"}, "scenario.kind must be generated or commonroad, got 'osm'"),
    ([1, 2], "scenario must be a map"),
])
def test_a_bad_scenario_spec_is_refused_naming_the_field(spec, field):
    with pytest.raises(wire.WireError, match=field):
        messages.read_scenario(spec)
