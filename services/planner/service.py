"""The planner service: plans every cycle of the runs assigned to this replica.

It listens to all observations and goals but keeps only those whose `planner` field names
this replica (the simulator assigns each run to exactly one), and a run's scene, observations
and result only from the simulator that sent its first one (the key's sender chunk). Uniform settings are planned
as soon as the observation arrives; RL settings wait for the world model's goal for the same
cycle, at most GOAL_TIMEOUT seconds (GOAL_PATIENCE while a world model stays alive: a slow
one on a loaded machine is not a missing one), then answer with an error the simulator turns
into a failed run. The scene (Gamma, road bounds) comes once per run, or on demand from the
simulator if this replica missed it. The planning code is the in-process Planner.
"""
from __future__ import annotations

import json
import queue
import time
import zlib
from collections import OrderedDict

import numpy as np

from l2s.net import messages, wire
from l2s.net.bus import Bus, env_number, run_key_parts, run_keys, run_service, sim_keys
from l2s.net.owners import RunOwners
from l2s.net.peers import PeerView, StallClock
from l2s.core.action import PAPER_DOMAIN, ActionDomain
from l2s.core.geometry import RoadBounds, reference_path
from l2s.core.setting import SettingError, needs_goal, parse_setting
from l2s.planner.config import PlannerConfig
from l2s.planner.footprint import footprint_trajectory
from l2s.planner.planner import Planner, view_steps
from l2s.planner.problem import Arrival, FrenetState, Obstacles, PlanningProblem

GOAL_TIMEOUT = 1.5          # s; L2S_GOAL_TIMEOUT overrides
GOAL_PATIENCE = 20.0        # s; L2S_GOAL_PATIENCE: the wait while a world model stays alive
                            # (below the simulator's PLAN_PATIENCE, so the reason names it)
SCENE_CACHE = 256
OWNERS_MAX = 4096           # runs whose simulator this replica remembers (first one wins)
TRAJ_KEYS = ("t", "s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot", "x", "y", "psi", "v", "a",
             "kappa")


def _stamp(msg: dict) -> dict:
    msg["_received"] = time.time()
    return msg


class SceneMissing(RuntimeError):
    """An observation's run has no scene here, and its simulator did not answer the query."""


class PlannerService:
    def __init__(self, bus: Bus, goal_timeout: float = GOAL_TIMEOUT,
                 goal_patience: float = GOAL_PATIENCE, peers: PeerView | None = None):
        self.bus, self.goal_timeout = bus, goal_timeout
        self.goal_patience = max(goal_patience, goal_timeout)
        self.peers = peers or PeerView(bus, ("world_model",))
        self.planner = Planner()
        self.planners: dict[str, Planner] = {}
        self.scenes: OrderedDict[str, tuple] = OrderedDict()
        self.rngs: dict[str, np.random.Generator] = {}
        self.pending: dict[tuple[str, int], dict] = {}
        self.keep: set[str] = set()      # runs whose scene asked for their candidate sets
        self.events: queue.Queue = queue.Queue()
        self.clock = StallClock()
        # run id -> the simulator that sent its first scene or observation (first one wins): a
        # simulator user cannot feed or end another simulator's runs (the key's sender chunk
        # is bound to the publishing user on a secure bus, l2s/net/acl.py)
        self.owners = RunOwners(bus, OWNERS_MAX, "message_refused")
        # run -> (observation, goal, goal message) whose scene neither came nor answered a query
        self.awaiting_scene: OrderedDict[str, tuple] = OrderedDict()
        self.warm_up()
        keys = run_keys()
        bus.subscribe(keys["scene"], self._mine(lambda m: self.events.put(("scene", m)), True),
                      "scene")
        bus.subscribe(keys["observation"],
                      self._mine(lambda m: self.events.put(("obs", _stamp(m))), True),
                      "observation")
        bus.subscribe(keys["goal"], self._mine(lambda m: self.events.put(("goal", _stamp(m)))),
                      "goal")
        bus.subscribe(keys["result"], self._on_result, "result")

    def warm_up(self) -> None:
        """Plan once before the liveliness token is declared: the first plan of a fresh
        process loads (or compiles) the numba kernels, which took over the simulator's plan
        timeout on a busy machine; a planner that is listed must answer in time."""
        from l2s.planner.scenes import BENCH_GOAL, scene

        problem = scene("straight4")
        self.planner.plan(problem, "B125")
        self.planner.plan(problem, "RL1", BENCH_GOAL)

    def _mine(self, put, from_simulator: bool = False):
        def handler(key, msg):
            wire.require(msg, "run_id", "planner")
            messages.check_run_id(msg["run_id"], f"{msg.get('type')}.run_id")  # before any key
            if msg["planner"] != self.bus.replica:
                return
            run_id, _topic, sender = run_key_parts(key)
            if run_id != str(msg["run_id"]):
                raise wire.WireError(f"run_id {msg['run_id']!r} under another run's key {key}")
            if from_simulator and not self._from_owner(run_id, sender, msg, claim=True):
                return
            put(msg)
        return handler

    def _from_owner(self, run_id: str, sender: str, msg: dict, claim: bool) -> bool:
        """Whether `sender` is the simulator of `run_id` (with `claim`: the first one to ask
        becomes it); a refusal is logged. The message must name its sender as simulator."""
        if claim and msg.get("simulator") == sender:
            owner = self.owners.claim(run_id, sender)
        else:
            owner = self.owners.owner(run_id)
        if owner is not None and sender == owner == msg.get("simulator"):
            return True
        self.owners.refuse(run_id, sender, "not from the run's simulator")
        return False

    def _on_result(self, key: str, msg: dict) -> None:
        run_id, _topic, sender = run_key_parts(key)
        messages.read_result(msg)         # validated once, here: the worker trusts "done"
        if run_id == str(msg["run_id"]) and run_id in self.owners and \
                self._from_owner(run_id, sender, msg, claim=False):
            self.events.put(("done", msg))

    # ----------------------------------------------------------------- scenes
    def _store_scene(self, msg: dict) -> None:
        messages.read_scene(msg)
        path = reference_path(np.asarray(msg["reference"], float))
        left, right = np.asarray(msg["road_left"], float), np.asarray(msg["road_right"], float)
        if left.shape != path.s.shape or right.shape != path.s.shape:
            raise wire.WireError("scene road bounds do not match Gamma's grid")
        planner = self._planner_for(msg.get("planner_config"))
        self.scenes[str(msg["run_id"])] = (path, RoadBounds(left, right), planner)
        if msg.get("keep_candidates") is True:
            self.keep.add(str(msg["run_id"]))
        # the simulator's seed rule for `random`; a scene that arrives twice (pushed, and
        # queried when an observation overtook it) must not restart the generator
        if "planner_seed" in msg and str(msg["run_id"]) not in self.rngs:
            self.rngs[str(msg["run_id"])] = np.random.default_rng(int(msg["planner_seed"]))
        self.scenes.move_to_end(str(msg["run_id"]))
        while len(self.scenes) > SCENE_CACHE:
            self.scenes.popitem(last=False)

    def _planner_for(self, config) -> Planner:
        """The default planner, or one per distinct config a scene asks for (CommonRoad runs
        plan the KS vehicle's rear axle); a few configs at most, kept for the process."""
        if config is None:
            return self.planner
        key = json.dumps(config, sort_keys=True)
        if key not in self.planners:
            self.planners[key] = Planner(PlannerConfig.from_dict(config))
        return self.planners[key]

    def _scene(self, run_id: str, simulator: str):
        if run_id in self.scenes:
            self.scenes.move_to_end(run_id)
        else:
            replies = self.bus.query(f"{sim_keys(simulator)['scene']}/{run_id}", timeout=2.0)
            if not replies:
                raise SceneMissing(f"no scene for run {run_id} from simulator {simulator}")
            self._store_scene(wire.decode(replies[0], "scene"))
        return self.scenes[run_id]

    # ----------------------------------------------------------------- worker
    def run_forever(self) -> None:
        while not self.bus.stop.is_set():
            try:
                kind, msg = self.events.get(timeout=0.05)
            except queue.Empty:
                kind, msg = None, None
            try:
                if kind == "scene":
                    self._store_scene(msg)
                    parked = self.awaiting_scene.pop(str(msg["run_id"]), None)
                    if parked is not None:       # the observation that overtook it
                        self._plan(*parked)
                elif kind == "obs":
                    self._on_observation(msg)
                elif kind == "goal":
                    self._on_goal(msg)
                elif kind == "done":
                    run_id = str(msg["run_id"])
                    self.scenes.pop(run_id, None)
                    self.awaiting_scene.pop(run_id, None)
                    self.rngs.pop(run_id, None)
                    self.keep.discard(run_id)
                    self.owners.release(run_id)
                    self.bus.forget_publishers(f"l2s/run/{run_id}/")
            except Exception as exc:
                self.bus.log("worker_error", level="error", error=f"{type(exc).__name__}: {exc}")
            try:
                stalled = self.clock.tick()      # our own stall is not the world model's delay
                if stalled:
                    self.bus.log("stalled", level="warning", seconds=round(stalled, 2))
                for slot in self.pending.values():
                    slot["deadline"] += stalled
                if self.events.empty():          # a goal already queued is not a late one
                    self._expire()
            except Exception as exc:             # never the end of the worker
                self.bus.log("worker_error", level="error", error=f"{type(exc).__name__}: {exc}")

    def _on_observation(self, msg: dict) -> None:
        messages.read_observation(msg)
        key = (str(msg["run_id"]), int(msg["cycle"]))
        try:
            wait_for_goal = needs_goal(str(msg["setting"]))
        except SettingError:
            wait_for_goal = False      # planned at once, so the error reply names the setting
        if not wait_for_goal:
            return self._plan(msg, None)
        slot = self.pending.setdefault(key, self._slot())
        slot["obs"] = msg
        if "goal" in slot:
            self._plan(self.pending.pop(key)["obs"], slot["goal"], slot["goal_msg"])

    def _on_goal(self, msg: dict) -> None:
        messages.read_goal(msg)
        key = (str(msg["run_id"]), int(msg["cycle"]))
        slot = self.pending.setdefault(key, self._slot())
        slot["goal"] = np.asarray(msg["goal"], float)
        slot["goal_msg"] = msg
        if "obs" in slot:
            self._plan(self.pending.pop(key)["obs"], slot["goal"], msg)

    def _slot(self) -> dict:
        return {"deadline": time.time() + self.goal_timeout, "since": time.monotonic()}

    def _expire(self) -> None:
        now = time.time()
        more = self.goal_patience - self.goal_timeout    # what a live world model gets beyond
        for key in [k for k, s in self.pending.items() if s["deadline"] < now]:
            slot = self.pending[key]
            alive = self.peers.alive_since("world_model", slot["since"])
            if alive and now <= slot["deadline"] + more:
                continue                   # a live world model that is slow: keep waiting
            self.pending.pop(key)
            if "obs" not in slot:
                continue
            if alive:
                why = (f"no goal from world_model within {self.goal_patience:.1f} s although "
                       "it is alive (world model overloaded or stuck)")
            else:
                why = (f"no goal from world_model within {self.goal_timeout:.1f} s "
                       "(world_model unavailable)")
            self._reply_error_quietly(slot["obs"], why)

    def _plan(self, msg: dict, goal, goal_msg: dict | None = None) -> None:
        run_id = str(msg["run_id"])
        try:
            path, road, planner = self._scene(run_id, str(msg["simulator"]))
            pred = msg["predictions"]
            problem = PlanningProblem(
                path=path, road=road, ego=FrenetState(*[float(v) for v in msg["ego_frenet"]]),
                obstacles=Obstacles(np.asarray(pred["poses"], float).reshape(-1, planner.t.size, 3),
                                    np.asarray(pred["dims"], float).reshape(-1, 2)),
                desired_speed=float(msg["desired_speed"]),
                max_proposal_speed=(None if msg.get("max_proposal_speed") is None
                                    else float(msg["max_proposal_speed"])),
                domain=(PAPER_DOMAIN if msg.get("action_domain") is None
                        else ActionDomain.from_array(msg["action_domain"])),
                arrival=(None if msg.get("arrival") is None
                         else Arrival.from_array(msg["arrival"])),
                fallback_domain=(None if msg.get("fallback_domain") is None
                                 else ActionDomain.from_array(msg["fallback_domain"])))
            if goal_msg is not None:      # an agent trained in the scene's domain proposes there
                problem = problem.for_agent(goal_msg.get("agent_domain") or "paper")
            # one generator per run (the `random` setting): seeded by the scene, else the id
            rng = self.rngs.get(run_id)
            if rng is None:
                rng = self.rngs[run_id] = np.random.default_rng(zlib.crc32(run_id.encode()))
            keep = run_id in self.keep
            result = planner.plan(problem, str(msg["setting"]), goal, rng, keep_candidates=keep)
        except SceneMissing as exc:
            # its simulator did not answer (frozen, or busy): the scene it pushed before this
            # observation is still on its way, so the cycle waits for it rather than failing
            # the run (the simulator's plan deadline counts only its own running time)
            self.awaiting_scene[run_id] = (msg, goal, goal_msg)
            while len(self.awaiting_scene) > SCENE_CACHE:
                self.awaiting_scene.popitem(last=False)
            return self.bus.log("scene_awaited", level="warning", run_id=run_id, error=str(exc))
        except (ValueError, RuntimeError) as exc:
            return self._reply_error_quietly(msg, f"{type(exc).__name__}: {exc}")
        traj = {k: np.asarray(result.trajectory[k], float) for k in TRAJ_KEYS}
        timing = {"observation_received_at": msg["_received"], "sent_at": time.time()}
        if goal_msg is not None:
            timing.update(goal_received_at=goal_msg["_received"],
                          goal_sent_at=goal_msg.get("sent_at"),
                          world_model_received_at=goal_msg.get("received_at"),
                          inference_ms=goal_msg.get("inference_ms"))
        self.bus.publish(run_keys(run_id, self.bus.replica)["plan"], messages.plan(
            run_id=run_id, cycle=msg["cycle"], planner=self.bus.replica, trajectory=traj,
            stats=result.stats.to_dict(), timing=timing))
        if keep:   # after the plan: the closed loop never waits for the viewer's copy
            self.bus.publish(run_keys(run_id, self.bus.replica)["candidates"], candidate_message(
                run_id, int(msg["cycle"]), self.bus.replica, str(msg["setting"]), result,
                planner.config.vehicle))

    def _reply_error_quietly(self, msg: dict, error: str) -> None:
        try:
            self._reply_error(msg, error)
        except Exception as exc:
            self.bus.log("worker_error", level="error", run_id=msg.get("run_id"),
                         error=f"{type(exc).__name__}: {exc}")

    def _reply_error(self, msg: dict, error: str) -> None:
        self.bus.log("plan_error", level="warning", run_id=msg.get("run_id"), error=error)
        self.bus.publish(run_keys(str(msg["run_id"]), self.bus.replica)["plan"], messages.plan(
            run_id=msg["run_id"], cycle=msg["cycle"], planner=self.bus.replica, error=error))


def candidate_message(run_id: str, cycle: int, planner: str, setting: str, result,
                      vehicle=None) -> bytes:
    """The `candidates` message of one cycle: the setting's own set (not a fallback's),
    downsampled, with the executed plan and, for RL settings, the agent's proposal (the
    zero offset, row 0 of the neighbourhood). All poses are footprint centres (the kept
    candidates are; a KS run plans the rear axle, so its plan is moved the same way)."""
    traj = result.trajectory if vehicle is None else footprint_trajectory(result.trajectory,
                                                                          vehicle)
    steps = view_steps(len(traj["x"]))
    chosen = np.stack([traj["x"][steps], traj["y"][steps]], axis=-1)
    # row 0 is the agent's proposal in both RL kinds (the neighbourhood's zero offset, and
    # the first goal of the adaptive setting's first layer, the proposal alone or its rings)
    proposal = 0 if parse_setting(setting).needs_goal else None
    return messages.candidates(
        run_id=run_id, cycle=cycle, planner=planner, setting=setting,
        origin=(float(traj["x"][0]), float(traj["y"][0])),
        xy=result.candidate_poses(), classes=result.classes, chosen=chosen,
        proposal=proposal, fallback=result.stats.fallback)


def main() -> None:
    from l2s.planner.buffers import set_planner_threads

    settings: dict = {}

    def prepare() -> None:                  # settings first: a bad one needs no session
        set_planner_threads(env_number("L2S_PLANNER_THREADS", 1, int, minimum=1))
        settings["goal_timeout"] = env_number("L2S_GOAL_TIMEOUT", GOAL_TIMEOUT, minimum=0.01)
        settings["goal_patience"] = env_number("L2S_GOAL_PATIENCE", GOAL_PATIENCE, minimum=0.01)

    run_service("planner", lambda bus: PlannerService(bus, **settings), prepare)
