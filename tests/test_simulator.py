import dataclasses
import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from l2s.core.geometry import poses_along
from l2s.planner.planner import PlanResult
from l2s.planner.generation import trajectory
from l2s.planner.planner import CycleStats
from l2s.sim.env import BatchedEnv, L2SEnv
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.evaluate import evaluate, run_episode
from l2s.sim.generator import (SUITE_ID, corridor_exists, generate_scenario,
                                          generate_suite)
from l2s.sim.roads import lanes_of, make_road
from l2s.sim.scenario import EgoStart, Goal, Obstacle, Scenario
from l2s.planner.config import PlannerConfig
from l2s.planner.planner import Planner

R1 = "0123456789abcdef" * 2       # a run id in the gateway's format (32 lowercase hex)


def straight_scenario(obstacles=(), lanes=1, width=3.5, goal=(80.0, 100.0), time_limit=20.0,
                      v0=10.0, desired=10.0, length=160.0):
    road = make_road("straight", length, lanes, width)
    n = int(round((time_limit + 3.0) / 0.1)) + 1
    t = np.arange(n) * 0.1
    obs = []
    for k, (s, d, v, first) in enumerate(obstacles):
        poses = poses_along(road.base, s + v * t[: n - first], d)
        obs.append(Obstacle(id=k + 1, length=4.5, width=1.8, poses=poses,
                            speed=np.full(n - first, v), first_step=first))
    s_ref = np.arange(5.0, length + 1e-9, 2.0)      # Gamma starts 5 m into the road
    ref = np.column_stack(road.base.to_cartesian(s_ref, np.zeros_like(s_ref)))
    return Scenario(name="hand", lanes=lanes_of(road), reference=ref, obstacles=obs,
                    ego=EgoStart(5.0, 0.0, 0.0, v0), goal=Goal(goal[0], goal[1], -1.75, 1.75,
                                                                0.0, time_limit),
                    time_limit=time_limit, desired_speed=desired)


def forced_plan(ep: Episode, goal) -> PlanResult:
    """A plan that ignores every check (to trigger the simulator's own outcome checks)."""
    tr = trajectory(ep.path, ep.frenet, goal, ep.planner.t)
    st = CycleStats("forced", 1, {"feasible": 1, "invalid": 0, "kinematic": 0, "boundary": 0,
                                  "obstacle": 0}, list(goal), "feasible", {"total": 0.0},
                    runtime_ms={"total": 0.0})
    return PlanResult(tr, st, np.array([goal]), np.zeros(1, np.int8))


def run_until_done(ep, goal_fn):
    while not ep.done:
        r, te, tr, info = ep.apply(forced_plan(ep, goal_fn(ep)))
    return ep.outcome


def test_generator_is_deterministic_and_suites_are_disjoint():
    a, b = generate_scenario("test", 7, 3), generate_scenario("test", 7, 3)
    assert np.array_equal(a.reference, b.reference)
    assert all(np.array_equal(x.poses, y.poses) for x, y in zip(a.obstacles, b.obstacles))
    assert a.meta == b.meta and a.goal == b.goal
    c = generate_scenario("train", 7, 3)
    assert not np.array_equal(a.reference[:5], c.reference[:5]) or a.meta != c.meta
    suite = generate_suite("val", 3, 1)
    assert [s.name for s in suite] == ["val-1-0000", "val-1-0001", "val-1-0002"]
    with pytest.raises(ValueError, match="unknown suite"):
        generate_suite("bogus", 1, 0)


@pytest.mark.parametrize("suite", list(SUITE_ID))
def test_generated_scenarios_follow_the_solvability_rule(suite):
    for i in range(15):
        sc = generate_scenario(suite, 0, i)
        assert corridor_exists(sc)                      # R2 on the finished scenario
        assert 1 <= len(sc.obstacles) <= 4
        v0 = sc.ego.v
        for ob in sc.obstacles:                         # R1 speeds; R4 goal region free
            assert ob.speed.max() <= 0.8 * v0 + 1e-9
            s, d = sc.path.to_curvilinear(ob.poses[: sc.steps, 0], ob.poses[: sc.steps, 1])
            inside = ((s + 2.25 >= sc.goal.s_lo) & (s - 2.25 <= sc.goal.s_hi)
                      & (np.abs(d) < sc.goal.d_hi + 0.9))
            assert not inside.any()
        first = sc.obstacles[0]
        s0, d0 = sc.path.to_curvilinear(first.poses[0, 0], first.poses[0, 1])
        assert s0 >= 29.0 and abs(d0) < 0.5 * 1.61 + 0.9          # blocks Gamma


def test_corridor_rule_rejects_a_blocked_road():
    sc = straight_scenario(obstacles=[(40.0, 0.0, 0.0, 0)], lanes=1, width=3.5).prepare()
    assert not corridor_exists(sc)
    sc2 = straight_scenario(obstacles=[(40.0, 0.0, 0.0, 0)], lanes=2).prepare()
    assert corridor_exists(sc2)


def _moving_car(length_s: float = 10.0, speed: float = 2.0) -> Obstacle:
    """A car in the second lane with a recorded trajectory of `length_s` seconds."""
    t = np.arange(int(round(length_s / 0.1)) + 1) * 0.1
    road = make_road("straight", 160.0, 2, 3.5)
    poses = poses_along(road.base, 40.0 + speed * t, 3.5)
    return Obstacle(id=7, length=4.5, width=1.8, poses=poses, speed=np.full(t.size, speed))


def test_a_scenario_prepared_early_still_predicts_obstacles_over_the_planner_horizon():
    """The generator and the CommonRoad reader prepare a scenario before any planner config
    is known; an episode planning 5 s ahead must still see each obstacle's true 5 s
    trajectory, not its pose at 3 s repeated."""
    car = _moving_car()
    sc = dataclasses.replace(straight_scenario(lanes=2, time_limit=1.0), obstacles=[car])
    sc.prepare()                                            # as the loaders do
    ep = Episode(sc, EpisodeConfig("B125", planner=PlannerConfig(horizon=5.0)))
    poses = ep.problem().obstacles.poses
    assert poses.shape == (1, 51, 3)
    assert np.allclose(poses[0], car.poses[:51])
    ep.run_cycle()                                          # and the planner accepts it


def test_longer_obstacle_tables_leave_what_a_shorter_horizon_sees_unchanged():
    """A scenario shared by episodes of different horizons: its tables grow to the longest
    and never shrink, and what a shorter horizon reads stays the same."""
    car = _moving_car()
    sc = dataclasses.replace(straight_scenario(lanes=2, time_limit=1.0), obstacles=[car])
    before = [a.copy() for a in sc.prepare(3.0).obstacle_window(10, 31)]
    after = sc.prepare(5.0).obstacle_window(10, 31)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    assert np.allclose(sc.prepare(3.0).obstacle_window(0, 51)[0][0], car.poses[:51])


def test_outcome_success_and_reward_sums_to_one_plus_sparse():
    ep = Episode(straight_scenario(), EpisodeConfig(setting="B125"))
    rewards = []
    while not ep.done:
        r, *_ = ep.run_cycle()
        rewards.append(r)
    assert ep.outcome == "success"
    assert sum(rewards) == pytest.approx(2.0, abs=0.02)


def test_outcome_collision_with_an_unpredicted_obstacle():
    # a car that appears (enters the scene) right beside the ego path at step 20
    sc = straight_scenario(obstacles=[(26.0, 0.0, 0.0, 20)])
    ep = Episode(sc, EpisodeConfig(setting="B125"))
    assert run_until_done(ep, lambda e: (0.0, 10.0, 1.5)) == "collision"


def test_outcome_collision_when_driving_into_a_parked_car():
    ep = Episode(straight_scenario(obstacles=[(30.0, 0.0, 0.0, 0)], lanes=2))
    assert run_until_done(ep, lambda e: (0.0, 10.0, 1.5)) == "collision"
    assert ep.last_reward < 0


def test_outcome_boundary_when_leaving_the_road():
    ep = Episode(straight_scenario(lanes=1))
    assert run_until_done(ep, lambda e: (-3.0, 10.0, 1.5)) == "boundary"


def test_outcome_timelimit():
    ep = Episode(straight_scenario(time_limit=4.0), EpisodeConfig(setting="B125"))
    while not ep.done:
        _, te, tr, _ = ep.run_cycle()
    assert ep.outcome == "timelimit" and tr and not te


def test_outcome_planner_failure_when_the_road_is_walled_off():
    wall = [(20.0, d, 0.0, 0) for d in (-1.2, 0.6, 2.4, 4.2)]
    ep = Episode(straight_scenario(obstacles=wall, lanes=2, v0=12.0), EpisodeConfig(setting="B125"))
    while not ep.done:
        ep.run_cycle()
    assert ep.outcome == "planner_failure"


def test_single_track_tracking_follows_the_plan():
    ep = Episode(straight_scenario(), EpisodeConfig(setting="B125", tracking="single_track"))
    while not ep.done:
        ep.run_cycle()
    assert ep.outcome == "success"
    assert max(abs(r["d"]) for r in ep.ego_log) < 0.3


def test_observation_sets_do_not_depend_on_obstacle_order():
    obstacles = [(30.0, 0.2, 0.0, 0), (60.0, 3.5, 3.0, 0), (45.0, -0.5, 1.0, 0)]
    a = Episode(straight_scenario(obstacles=obstacles, lanes=2)).observation()
    b = Episode(straight_scenario(obstacles=obstacles[::-1], lanes=2)).observation()
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert a["obstacles_mask"].sum() == 3 and a["lanelets_mask"].sum() >= 2


def test_check_env_passes():
    env = L2SEnv(suite="train", seed=0, setting="RL")
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)


def test_env_reset_is_seeded():
    e1, e2 = L2SEnv(seed=0), L2SEnv(seed=0)
    o1, i1 = e1.reset(seed=11)
    o2, i2 = e2.reset(seed=11)
    assert i1 == i2 and all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_batched_env_steps_and_autoresets():
    from l2s.planner.config import PlannerConfig

    no_fallback = EpisodeConfig("RL", planner=PlannerConfig(fallback_setting=""))
    env = BatchedEnv(3, suite="train", seed=1, setting="RL", config=no_fallback)
    obs = env.reset()
    assert obs["ego"].shape == (3, 14)
    finished = 0
    for _ in range(30):
        acts = np.tile([5.0, 15.0, 0.3], (3, 1))       # infeasible: ends episodes at once
        obs, rew, term, trunc, infos = env.step(acts)
        finished += int(np.sum(term | trunc))
        assert obs["ego"].shape == (3, 14)
    assert finished >= 30                            # every step ends an episode here
    assert all(i["outcome"] == "planner_failure" and "final_observation" in i for i in infos)


def test_training_env_penalises_fallback_cycles_and_continues():
    env = L2SEnv(suite="train", seed=2, setting="RL")
    env.reset(seed=2)
    _, reward, term, trunc, info = env.step(np.array([5.0, 15.0, 0.3], np.float32))
    assert info["stats"]["fallback"] == "uniform" and not (term or trunc)
    assert reward < -0.9


def test_b800_solves_a_small_test_suite():
    planner = Planner()
    outcomes = [run_episode(generate_scenario("test", 0, i), EpisodeConfig("B800"), planner).outcome
                for i in range(10)]
    assert outcomes.count("success") >= 9


def test_eval_is_resumable(tmp_path):
    facs = [lambda i=i: generate_scenario("test", 0, i) for i in range(3)]
    out = tmp_path / "r.json"
    res = evaluate(facs[:2], EpisodeConfig("B125"), "s", str(out), progress=False)
    res2 = evaluate(facs, EpisodeConfig("B125"), "s", str(out), progress=False)
    lines = (tmp_path / "r.json.episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3                            # only the new episode was run
    assert res2["episodes_detail"][:2] == res["episodes_detail"]
    data = json.loads(out.read_text())
    for key in ("success_rate", "collision_rate", "boundary_rate", "timelimit_rate",
                "planner_failure_rate", "samples_per_cycle", "feasible_share", "outcome_shares",
                "min_obstacle_distance_m", "runtime_ms", "episodes_detail"):
        assert key in data
    assert set(data["episodes_detail"][0]["speed_at_s"]) == {"3", "5", "7"}


class _QuietBus:
    """Just enough of l2s.net.bus.Bus for a SimulatorService without a network."""
    replica = "sim-test"

    def __getattr__(self, _name):
        return lambda *a, **k: None


def test_a_plan_queued_behind_a_busy_worker_is_not_a_missing_plan():
    import time

    from services.simulator.service import Run, SimulatorService

    svc = SimulatorService(_QuietBus(), plan_timeout=3.0)
    run = Run(R1, Episode(generate_scenario("test", 0, 0), EpisodeConfig("B125")), "B125",
              planner="p0", cycle=3, deadline=time.time() - 1.0)
    svc.runs[R1] = run
    run.plan_queued = 3                        # its plan arrived, the worker has not got to it
    svc._check_deadlines()
    assert R1 in svc.runs
    run.plan_queued = 2                        # only an older cycle's plan: really missing
    svc._check_deadlines()
    assert R1 not in svc.runs
    assert "no plan from planner p0" in svc.outbox[R1]["reason"]


class _PeersBus(_QuietBus):
    """A bus whose liveliness get answers `found` and whose events the test sends."""

    def __init__(self, found=None):
        self.found = found or {}
        self.watchers = {}

    def alive(self, service, timeout=1.0):
        return list(self.found.get(service, []))

    def watch_alive(self, service, callback):
        self.watchers[service] = callback


def _waiting_sim(found=None, peer_wait=10.0):
    from services.simulator.service import Run, SimulatorService

    bus = _PeersBus(found)
    svc = SimulatorService(bus, peer_wait=peer_wait)
    svc.runs[R1] = Run(R1, None, "RL2", {"kind": "generated", "suite": "test", "seed": 0,
                                             "index": 1})
    svc._begin(R1)
    return svc, bus


def test_a_run_not_yet_started_waits_for_its_peers_instead_of_failing():
    """No planner or world model alive when the run is built (a restart, a stall, a process
    that has just started): the run waits, and starts as soon as liveliness says they are up."""
    svc, bus = _waiting_sim()
    assert R1 in svc.runs and not svc.outbox and svc.runs[R1].planner == ""
    bus.watchers["planner"]("plan0", True)
    svc._start_waiting()
    assert svc.runs[R1].planner == "" and not svc.outbox       # RL2 needs a world model too
    bus.watchers["world_model"]("wm0", True)
    svc._start_waiting()
    assert svc.runs[R1].planner == "plan0" and svc.runs[R1].wait_until == 0.0


def test_a_waiting_run_asks_liveliness_and_fails_naming_the_missing_peer_at_its_deadline():
    svc, bus = _waiting_sim({"planner": ["plan0"]}, peer_wait=0.0)
    assert "no planner" not in svc.outbox[R1]["reason"]
    assert svc.outbox[R1]["reason"] == ("world_model unavailable: RL settings need a live "
                                          "world_model (waited 0.0 s)")
    svc, bus = _waiting_sim({"planner": ["plan0"], "world_model": ["wm0"]}, peer_wait=0.0)
    assert not svc.outbox and svc.runs[R1].planner == "plan0"   # the get found them


def test_a_stalled_simulator_gives_its_runs_back_the_time_it_was_stopped():
    """A simulator frozen (SIGSTOP) past its runs' plan deadlines must not blame the planner
    when it wakes: deadlines count its own running time."""
    import time

    from services.simulator.service import Run, SimulatorService

    svc = SimulatorService(_PeersBus(), plan_timeout=3.0)
    run = Run(R1, Episode(generate_scenario("test", 0, 0), EpisodeConfig("B125")), "B125",
              planner="p0", cycle=3, deadline=time.time() + 1.0)
    svc.runs[R1] = run
    svc.clock.last -= 12.0                          # the process was stopped for 12 s
    svc._shift_deadlines(svc.clock.tick())
    svc._check_deadlines()
    assert R1 in svc.runs and run.deadline > time.time() + 10.0

def test_a_planner_that_stays_alive_gets_the_patience_one_that_left_does_not():
    """Past the plan timeout, a run ends only when its planner has left or restarted since
    the observation went out; a live, slow planner gets up to the plan patience."""
    import time

    from services.simulator.service import Run, SimulatorService

    bus = _PeersBus()
    svc = SimulatorService(bus, plan_timeout=3.0, plan_patience=30.0)
    bus.watchers["planner"]("p0", True)

    def in_flight(rid, age):
        run = Run(rid, Episode(generate_scenario("test", 0, 0), EpisodeConfig("B125")), "B125",
                  planner="p0", cycle=3)
        svc.runs[rid] = run
        svc._send_observation(run)
        run.deadline -= age                         # the observation went out `age` s ago
        return run

    in_flight(R1, 5.0)
    svc._check_deadlines()
    assert R1 in svc.runs                           # 5 s, planner alive: still waiting
    svc.runs[R1].deadline = time.time() - 27.1      # past the patience (30 s after sending)
    svc._check_deadlines()
    assert svc.outbox[R1]["reason"] == ("no plan from planner p0 within 30.0 s although it "
                                        "is alive (planner overloaded or stuck)")
    r2 = "b" * 32
    in_flight(r2, 5.0)
    bus.watchers["planner"]("p0", False)            # it died (and came back) meanwhile
    bus.watchers["planner"]("p0", True)
    svc._check_deadlines()
    assert svc.outbox[r2]["reason"] == "no plan from planner p0 within 3.0 s (planner unavailable)"


def test_a_run_whose_first_plan_died_with_its_planner_starts_again_bounded():
    """A run handed to a planner in the moment it died has executed nothing: it waits for a
    live planner again and starts there, instead of failing; after FIRST_PLAN_RETRIES such
    losses it fails with the planner named (a scene that kills every planner still ends)."""
    from services.simulator.service import FIRST_PLAN_RETRIES, Run, SimulatorService

    bus = _PeersBus()
    svc = SimulatorService(bus, plan_timeout=3.0, plan_patience=30.0, peer_wait=10.0)
    bus.watchers["planner"]("p0", True)
    run = Run(R1, Episode(generate_scenario("test", 0, 0), EpisodeConfig("B125")), "B125",
              planner="p0")
    svc.runs[R1] = run
    svc._send_observation(run)
    for attempt in range(1, FIRST_PLAN_RETRIES + 1):
        dead, spare = f"p{attempt - 1}", f"p{attempt}"
        run.deadline -= 5.0                         # the first plan is overdue ...
        bus.watchers["planner"](dead, False)        # ... and its planner is gone
        svc._check_deadlines()
        assert R1 in svc.runs and not svc.outbox and run.retries == attempt
        assert run.planner == "" and run.wait_until > 0.0     # waiting, not failed
        svc._start_waiting()
        assert run.planner == ""                    # no planner alive: it goes on waiting
        bus.watchers["planner"](spare, True)        # a planner is back: it starts there
        svc._start_waiting()
        assert run.planner == spare and run.wait_until == 0.0 and run.deadline > 0.0
    last = f"p{FIRST_PLAN_RETRIES}"
    run.deadline -= 5.0
    bus.watchers["planner"](last, False)
    svc._check_deadlines()
    assert svc.outbox[R1]["reason"] == (f"no plan from planner {last} within 3.0 s "
                                        "(planner unavailable)")
