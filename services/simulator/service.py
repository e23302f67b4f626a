"""The simulator service: runs episodes on request, one planning cycle per message round.

Per run: the gateway's `start` query (addressed to this replica) creates the Episode; the
service picks the least-loaded live planner replica, publishes the scene once and an
observation every cycle, applies the plan that comes back and finally publishes the result.
Results stay in an outbox until the gateway acknowledges them, so a gateway restart loses
nothing. A run that has not started waits up to PEER_WAIT seconds for a planner (and, RL, a
world model) to be alive; a run whose planner sends nothing for PLAN_TIMEOUT seconds of this
process's own running time ends with outcome `error` and a reason naming the peer, unless
that planner has stayed alive (its liveliness token held since the observation went out):
a slow planner on a loaded machine gets up to PLAN_PATIENCE seconds. Other runs carry on.
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from l2s.core.outcomes import ERROR
from l2s.core.setting import needs_goal, parse_setting
from l2s.net import messages
from l2s.net.bus import Bus, env_number, run_key_parts, run_keys, run_service, sim_keys
from l2s.net.peers import PeerView, StallClock
from l2s.planner.config import PlannerConfig
from l2s.sim.commonroad_io import load_commonroad_bytes
from l2s.sim.commonroad_verdict import commonroad_fields
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.generator import generate_scenario, scenario_name
from l2s.sim.metrics import error_summary

PLAN_TIMEOUT = 3.0          # s; L2S_PLAN_TIMEOUT overrides
PLAN_PATIENCE = 30.0        # s; L2S_PLAN_PATIENCE: how long a planner that stays alive may take
CONCURRENCY = 8             # runs at a time; L2S_SIM_CONCURRENCY overrides
PEER_WAIT = 30.0            # s a run not yet started waits for its peers; L2S_PEER_WAIT overrides
FIRST_PLAN_RETRIES = 2      # times a run whose first plan was lost with its planner starts again
# (30 s: a planner restarted on a machine with load average ~11 took over 10 s to be back)
OUTBOX_REPLY_MAX = 20


@dataclass
class Run:
    run_id: str
    episode: Episode | None          # None until the worker has built the scenario
    setting: str
    spec: dict = field(default_factory=dict)
    replan_steps: int = 1
    keep_candidates: bool = False    # the viewer asked for every cycle's candidate set
    planner: str = ""
    cycle: int = 0
    deadline: float = 0.0
    plan_queued: int = -1            # cycle whose plan has arrived and waits for the worker
    sent_at: float = 0.0
    sent_mono: float = 0.0           # time.monotonic() of the observation: the planner's token
                                     # must hold since then to be waited for past the deadline
    wait_until: float = 0.0          # built, waiting for a live planner / world model until then
    retries: int = 0                 # first plans lost with their planner (FIRST_PLAN_RETRIES)
    started_at: float = field(default_factory=time.time)
    reward: float = 0.0


def build_scenario(spec: dict):
    spec = messages.read_scenario(spec)
    if spec["kind"] == "generated":
        return generate_scenario(spec["suite"], spec["seed"], spec["index"])
    return load_commonroad_bytes(spec["xml"], spec["name"])


def planner_seed(run: Run) -> int:
    """The seed of the planner's generator (the `random` setting) for this run: the rule a
    suite evaluation uses (PlannerConfig.seed + scenario index), so results reproduce."""
    spec = run.spec or {}
    index = int(spec.get("index", 0)) if spec.get("kind") == "generated" else 0
    return PlannerConfig().seed + index


def scene_message(run: Run, simulator: str) -> bytes:
    ep = run.episode
    sc = ep.scenario
    g = ep.goal
    return messages.scene(
        run_id=run.run_id, setting=run.setting, scenario=sc.name, simulator=simulator,
        planner=run.planner, dt=sc.dt, time_limit=sc.time_limit, reference=sc.reference,
        road_left=ep.road.d_left, road_right=ep.road.d_right,
        goal={"s_lo": g.s_lo, "s_hi": g.s_hi, "d_lo": g.d_lo, "d_hi": g.d_hi, "t_lo": g.t_lo,
              "t_hi": g.t_hi},
        lanes=[{"id": ln.id, "center": ln.center, "left": ln.left, "right": ln.right}
               for ln in sc.lanes],
        obstacles=[{"id": o.id, "length": o.length, "width": o.width} for o in sc.obstacles],
        ego_start={"x": sc.ego.x, "y": sc.ego.y, "psi": sc.ego.psi, "v": sc.ego.v},
        planner_seed=planner_seed(run),
        planner_config=(None if ep.planner.config == PlannerConfig()
                        else ep.planner.config.to_dict()),
        keep_candidates=run.keep_candidates)


def observation_message(run: Run, simulator: str, sent_at: float | None = None) -> bytes:
    ep = run.episode
    problem = ep.problem(for_agent=False)     # the goal message names the agent's domain
    return messages.observation(
        run_id=run.run_id, cycle=run.cycle, t=ep.t, setting=run.setting, simulator=simulator,
        planner=run.planner, reward=run.reward, ego_frenet=problem.ego.as_tuple(),
        desired_speed=problem.desired_speed, poses=problem.obstacles.poses,
        dims=problem.obstacles.dims, obs=ep.observation(),
        sent_at=time.time() if sent_at is None else sent_at,
        max_proposal_speed=problem.max_proposal_speed,
        action_domain=None if problem.domain.is_paper else problem.domain.as_array(),
        arrival=None if problem.arrival is None else problem.arrival.as_array(),
        fallback_domain=(None if problem.fallback_domain is None
                         else problem.fallback_domain.as_array()))


def latency_breakdown(sent: float, timing: dict, received: float, applied: float) -> dict:
    """Where a cycle's time went (ms), from the timestamps each service adds (one clock on
    one machine; across machines the differences include clock offsets)."""
    ms = lambda a, b: None if a is None or b is None else round((b - a) * 1e3, 3)  # noqa: E731
    out = {"to_planner": ms(sent, timing.get("observation_received_at")),
           "planner_out": ms(timing.get("sent_at"), received), "apply": ms(received, applied)}
    if "goal_received_at" in timing:
        out.update(to_world_model=ms(sent, timing.get("world_model_received_at")),
                   world_model=ms(timing.get("world_model_received_at"), timing.get("goal_sent_at")),
                   inference=timing.get("inference_ms"),
                   goal_to_planner=ms(timing.get("goal_sent_at"), timing.get("goal_received_at")),
                   planning=ms(max(timing["goal_received_at"], timing["observation_received_at"]),
                               timing.get("sent_at")))
    else:
        out["planning"] = ms(timing.get("observation_received_at"), timing.get("sent_at"))
    return out


def failed_summary(run: Run, reason: str) -> dict:
    """The summary of a run that ended before its episode existed (bad scenario, crash)."""
    spec = run.spec or {}
    name = (scenario_name(spec.get("suite"), spec.get("seed"), spec.get("index", 0))
            if spec.get("kind") == "generated" else str(spec.get("name") or messages.UPLOAD_NAME))
    return error_summary(name, run.setting, reason)


def result_body(run: Run, simulator: str, reason: str = "",
                finished_at: float | None = None) -> dict:
    ep = run.episode
    finished_at = time.time() if finished_at is None else finished_at
    if ep is None:
        summary = failed_summary(run, reason)
        return messages.result_body(
            run_id=run.run_id, simulator=simulator, planner=run.planner, setting=run.setting,
            scenario=summary["scenario"], outcome=ERROR, reason=reason, summary=summary,
            cycles=[], trajectory={}, started_at=run.started_at, finished_at=finished_at)
    log = ep.ego_log
    traj = {k: np.array([r[k] for r in log], float) for k in ("t", "x", "y", "psi", "v", "a", "s", "d")}
    summary = ep.summary()
    if ep.judge is not None and ep.done and ep.outcome != ERROR:
        # a CommonRoad upload: CommonRoad's own verdict, as `l2s eval` reports it
        summary.update(commonroad_fields(ep))
    return messages.result_body(
        run_id=run.run_id, simulator=simulator, planner=run.planner, setting=run.setting,
        scenario=ep.scenario.name, outcome=ep.outcome, reason=ep.reason, summary=summary,
        cycles=ep.cycles, trajectory=traj, started_at=run.started_at, finished_at=finished_at)


class SimulatorService:
    def __init__(self, bus: Bus, concurrency: int = CONCURRENCY, plan_timeout: float = PLAN_TIMEOUT,
                 peer_wait: float = PEER_WAIT, peers: PeerView | None = None,
                 plan_patience: float = PLAN_PATIENCE):
        self.bus, self.concurrency, self.plan_timeout = bus, concurrency, plan_timeout
        self.plan_patience = max(plan_patience, plan_timeout)
        self.peer_wait = peer_wait
        self.runs: dict[str, Run] = {}
        self.outbox: dict[str, dict] = {}
        self.lock = threading.Lock()
        self.events: queue.Queue = queue.Queue()
        self.peers = peers or PeerView(bus, ("planner", "world_model"))
        self.clock = StallClock()
        me = sim_keys(bus.replica)
        bus.queryable(me["start"], self.on_start)
        bus.queryable(me["results"], self.on_results)
        bus.queryable(me["ack"], self.on_ack)
        bus.queryable(me["scene"] + "/*", self.on_scene)
        bus.subscribe(run_keys()["plan"], self.on_plan, expect="plan")

    # ---------------------------------------------------------------- queries
    def on_start(self, _key, msg) -> bytes:
        """Validate cheaply, take a slot and reply at once; the worker builds the scenario
        (CommonRoad parsing can take a second), so a dispatcher never times out on a run
        this replica has in fact accepted."""
        msg = messages.read_start(msg)      # no run id to answer: dropped
        run_id = msg["run_id"]
        reply = lambda ok, error=None, busy=False: messages.start_reply(  # noqa: E731
            run_id=run_id, accepted=ok, busy=busy, error=error)
        try:
            setting = str(msg["setting"])
            parse_setting(setting)
            spec = messages.read_scenario(msg["scenario"])
            steps = int(msg.get("replan_steps", 1))
            keep = msg.get("keep_candidates", False) is True
        except Exception as exc:
            self.bus.log("start_rejected", level="warning", run_id=run_id, reason=str(exc))
            return reply(False, str(exc))
        with self.lock:
            if run_id in self.runs or run_id in self.outbox:
                return reply(True)                      # idempotent re-dispatch
            if len(self.runs) >= self.concurrency:
                return reply(False, "simulator at capacity", busy=True)
            self.runs[run_id] = Run(run_id, None, setting, spec, steps, keep)
        self.events.put(("begin", run_id))
        self.bus.log("run_accepted", run_id=run_id, setting=setting)
        return reply(True)

    def on_results(self, _key, _msg) -> bytes:
        """Unacknowledged results (a page of them) and the ids of every run this replica
        holds, so the gateway can requeue runs a restarted simulator no longer knows."""
        with self.lock:
            items = list(self.outbox.values())[:OUTBOX_REPLY_MAX]
            held = list(self.runs) + list(self.outbox)
        return messages.results(simulator=self.bus.replica, results=items, held=held)

    def on_ack(self, _key, msg) -> bytes:
        ids = messages.read_ack(msg)
        with self.lock:
            for i in ids:
                self.outbox.pop(i, None)
        return messages.ack_reply(acked=len(ids))

    def on_scene(self, key, _msg) -> bytes:
        run_id = messages.check_run_id(key.rsplit("/", 1)[-1], "scene query's run id")
        with self.lock:
            run = self.runs.get(run_id)
        if run is None:
            raise ValueError(f"unknown run {run_id}")
        return scene_message(run, self.bus.replica)

    def on_plan(self, key, msg) -> None:
        messages.read_plan(msg)
        run = self.runs.get(str(msg["run_id"]))
        _run, _topic, sender = run_key_parts(key)
        # only the assigned planner: the key's sender chunk is the one a secure bus's router
        # binds to the publishing user (l2s/net/acl.py); the message's own field must agree
        if run is not None and sender == msg["planner"] == run.planner and _run == run.run_id:
            run.plan_queued = int(msg["cycle"])   # arrived in time, even if the worker is busy
            self.events.put(("plan", msg))

    # ----------------------------------------------------------------- worker
    def run_forever(self) -> None:
        while not self.bus.stop.is_set():
            try:
                kind, item = self.events.get(timeout=0.05)
            except queue.Empty:
                kind, item = None, None
            run_id = item if kind == "begin" else (item or {}).get("run_id")
            try:
                if kind == "begin":
                    self._begin(item)
                elif kind == "plan":
                    self._on_plan(item)
            except Exception as exc:   # the run fails with the reason; the worker lives on
                self._fail(run_id, exc)
            try:
                self._shift_deadlines(self.clock.tick())
                self._start_waiting()
                self._check_deadlines()
            except Exception as exc:   # never the end of the worker (and of every run)
                self.bus.log("worker_error", level="error", error=f"{type(exc).__name__}: {exc}")

    def _fail(self, run_id, exc: Exception) -> None:
        """A run whose handling raised ends with the reason; if ending it raises too, it is
        dropped with a log line, never re-raised (that would end the process)."""
        self.bus.log("worker_error", level="error", run_id=run_id,
                     error=f"{type(exc).__name__}: {exc}")
        run = self.runs.get(str(run_id))
        if run is None:
            return
        try:
            self._end(run, f"simulator error: {type(exc).__name__}: {exc}")
        except Exception as again:
            with self.lock:
                self.runs.pop(run.run_id, None)
            self.bus.log("run_dropped", level="error", run_id=run.run_id,
                         error=f"{type(again).__name__}: {again}")

    def _shift_deadlines(self, stalled: float) -> None:
        """Deadlines count this process's running time: after a stall (SIGSTOP, a starved
        machine) every run gets back the time it lost, so a planner is not blamed for it."""
        if not stalled:
            return
        with self.lock:
            runs = list(self.runs.values())
        for run in runs:
            if run.deadline:
                run.deadline += stalled
            if run.wait_until:
                run.wait_until += stalled
        self.bus.log("stalled", level="warning", seconds=round(stalled, 2), runs=len(runs))

    def _begin(self, run_id: str) -> None:
        run = self.runs.get(run_id)
        if run is None:
            return
        try:
            scenario = build_scenario(run.spec)
            # tracking "auto": CommonRoad uploads are driven by the KS model; the scene
            # message hands the planner service the matching planning config
            run.episode = Episode(scenario, EpisodeConfig(setting=run.setting,
                                                          replan_steps=run.replan_steps))
        except Exception as exc:
            return self._end(run, f"scenario: {exc}")
        run.wait_until = time.time() + self.peer_wait
        self._try_start(run)

    def _missing_peer(self, run: Run) -> str | None:
        if not self.peers.alive("planner"):
            return "planner"
        if needs_goal(run.setting) and not self.peers.alive("world_model"):
            return "world_model"
        return None

    def _start_waiting(self) -> None:
        with self.lock:
            waiting = [r for r in self.runs.values() if r.wait_until]
        for run in waiting:
            try:
                self._try_start(run)
            except Exception as exc:   # this run fails, the others still start
                self._fail(run.run_id, exc)

    def _try_start(self, run: Run) -> None:
        """Start a built run once its peers are alive; until `wait_until` it waits (a peer
        restarting or stalled for a moment costs no run that has not started), then it
        fails naming the missing peer. Liveliness is asked directly before failing (events
        can lag a peer that has just started)."""
        missing = self._missing_peer(run)
        if missing is not None and time.time() < run.wait_until:
            return
        for service in ("planner", "world_model"):
            if missing == service:
                self.peers.reconcile(service)
                missing = self._missing_peer(run)
        run.wait_until = 0.0
        waited = f" (waited {self.peer_wait:.1f} s)"
        if missing == "world_model":
            return self._end(run, "world_model unavailable: RL settings need a live world_model"
                             + waited)
        if missing == "planner":
            return self._end(run, "no planner available" + waited)
        planners = self.peers.alive("planner")
        with self.lock:
            others = [r.planner for r in self.runs.values()]
        load = {p: 0 for p in planners}
        for p in others:
            if p in load:
                load[p] += 1
        run.planner = min(planners, key=lambda p: (load[p], p))
        self.bus.publish(run_keys(run.run_id, self.bus.replica)["scene"],
                         scene_message(run, self.bus.replica))
        self._send_observation(run)

    def _send_observation(self, run: Run) -> None:
        run.sent_at, run.sent_mono = time.time(), time.monotonic()
        run.deadline = run.sent_at + self.plan_timeout
        self.bus.publish(run_keys(run.run_id, self.bus.replica)["observation"],
                         observation_message(run, self.bus.replica))

    def _on_plan(self, msg: dict) -> None:
        run = self.runs.get(str(msg["run_id"]))
        if run is None or int(msg["cycle"]) != run.cycle:
            return                                     # stale or foreign
        if not msg["ok"]:
            return self._end(run, f"planner {msg.get('planner')}: {msg.get('error')}")
        received = time.time()
        traj = {k: np.asarray(v) for k, v in msg["trajectory"].items()}
        stats = dict(msg["stats"])
        reward, _, _, _ = run.episode.apply_plan(traj, stats)
        now = time.time()
        stats["loop_ms"] = round((now - run.sent_at) * 1e3, 3)
        stats["latency_ms"] = latency_breakdown(run.sent_at, msg.get("timing") or {}, received, now)
        run.reward = reward
        if run.episode.done:
            return self._end(run, None)
        run.cycle += 1
        self._send_observation(run)

    def _check_deadlines(self) -> None:
        now = time.time()
        with self.lock:
            runs = list(self.runs.values())
        for run in runs:
            # a plan waiting in the queue (the worker was busy, e.g. building a large
            # CommonRoad scenario) is not a missing plan
            if not run.deadline or now <= run.deadline or run.plan_queued == run.cycle:
                continue
            # past the plan timeout: a planner that is still the live process we sent the
            # observation to is slow (a loaded machine, a burst of runs), not gone, and is
            # given up to the patience; one that left or restarted since has lost the cycle
            if self.peers.alive_since("planner", run.sent_mono, run.planner):
                if now > run.deadline + self.plan_patience - self.plan_timeout:
                    self._end_quietly(run, f"no plan from planner {run.planner} within "
                                      f"{self.plan_patience:.1f} s although it is alive "
                                      "(planner overloaded or stuck)")
            elif run.cycle == 0 and run.retries < FIRST_PLAN_RETRIES:
                self._start_again(run)
            else:
                self._end_quietly(run, f"no plan from planner {run.planner} within "
                                  f"{self.plan_timeout:.1f} s (planner unavailable)")

    def _start_again(self, run: Run) -> None:
        """A run whose first plan was lost with its planner has executed nothing, so it has
        not started: it waits for a live planner again as a new run does. Without this, a
        run handed to a planner in the moment between its death and this simulator's view
        of it failed (seen once in the planner-restart drill under load). Bounded by
        FIRST_PLAN_RETRIES, so a scene that takes down every planner it meets still ends.
        The worker's next `_start_waiting` (one loop later) starts it once a planner is alive."""
        run.retries += 1
        self.bus.log("run_restarted", run_id=run.run_id, planner=run.planner,
                     reason="first plan lost with its planner", retries=run.retries)
        run.deadline, run.planner = 0.0, ""
        run.wait_until = time.time() + self.peer_wait

    def _end_quietly(self, run: Run, error: str) -> None:
        try:
            self._end(run, error)
        except Exception as exc:
            self._fail(run.run_id, exc)

    def _end(self, run: Run, error: str | None) -> None:
        if error is not None and run.episode is not None:
            run.episode.abort(error)
        try:
            body = result_body(run, self.bus.replica, error or "")
        except Exception as exc:       # its summary cannot be made: an error result instead
            run.episode = None
            body = result_body(run, self.bus.replica,
                               f"simulator error: {type(exc).__name__}: {exc}")
        with self.lock:
            self.runs.pop(run.run_id, None)
            self.outbox[run.run_id] = body
        run.deadline = 0.0
        self.bus.publish(run_keys(run.run_id, self.bus.replica)["result"], messages.result(**body))
        self.bus.forget_publishers(f"l2s/run/{run.run_id}/")
        self.bus.log("run_finished", run_id=run.run_id, outcome=body["outcome"],
                     reason=body["reason"], cycles=len(body["cycles"]))


def main() -> None:
    from l2s.planner.buffers import set_planner_threads

    settings: dict = {}

    def prepare() -> None:                  # settings first: a bad one needs no session
        set_planner_threads(env_number("L2S_PLANNER_THREADS", 1, int, minimum=1))
        settings.update(
            concurrency=env_number("L2S_SIM_CONCURRENCY", CONCURRENCY, int, minimum=1),
            plan_timeout=env_number("L2S_PLAN_TIMEOUT", PLAN_TIMEOUT, minimum=0.01),
            plan_patience=env_number("L2S_PLAN_PATIENCE", PLAN_PATIENCE, minimum=0.01),
            peer_wait=env_number("L2S_PEER_WAIT", PEER_WAIT, minimum=0.0))

    run_service("simulator", lambda bus: SimulatorService(bus, **settings), prepare)
