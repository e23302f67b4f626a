"""The world-model service: one goal per observation for RL runs, all live runs batched.

Observations queue up while a forward pass runs; the next pass takes everything queued (up
to MAX_BATCH) in one call, so latency at low load stays that of batch 1 and throughput grows
with load. The recurrent state of each run lives here (BatchProposer) and is dropped when the
run's result is published. Device: $L2S_DEVICE (cpu | cuda; default cuda when present).

Agents: $L2S_CHECKPOINT, one checkpoint answering every run; without it, each world's shipped
agent (`l2s.world_model.checkpoints`: checkpoints/default for generated scenarios,
checkpoints/real for CommonRoad files, from $L2S_CHECKPOINTS or the package), as `l2s eval`
chooses. A run's world is read off its first observation: a CommonRoad run of an RL setting
(driven by the KS model) carries the scene's own action domain (`fallback_domain`), a
generated one does not; the run keeps that world's agent to its end. Every goal message
names the checkpoint and the action domain of the agent that answered.

State is kept only for runs whose observations name a live simulator, and for at most
$L2S_WM_MAX_RUNS runs (default 1024; the least recently observed is dropped beyond), so
forged run ids cannot grow the process without bound.
"""
from __future__ import annotations

import collections
import os
import queue
import time

import numpy as np

from l2s.core.observation_spec import OBS_KEYS
from l2s.core.setting import needs_goal
from l2s.net import messages
from l2s.net.bus import Bus, env_number, run_key_parts, run_keys, run_service
from l2s.net.owners import RunOwners
from l2s.net.peers import PeerView
from l2s.world_model.checkpoints import WORLDS, agent_domain_of, checkpoint_for
from l2s.world_model.device import set_torch_threads
from l2s.world_model.inference import BatchProposer

MAX_BATCH = 64
MAX_RUNS = 1024


class _RecentSet:
    """Ids of recently finished runs (bounded), to ignore their late observations."""

    def __init__(self, size: int):
        self.order: collections.deque = collections.deque(maxlen=size)
        self.items: set = set()

    def add(self, item) -> None:
        if len(self.order) == self.order.maxlen:
            self.items.discard(self.order[0])
        self.order.append(item)
        self.items.add(item)

    def __contains__(self, item) -> bool:
        return item in self.items


class Agent:
    """One loaded checkpoint: its proposer (the recurrent states of the runs it answers) and
    the action domain it proposes in on CommonRoad runs."""

    def __init__(self, checkpoint: str, device: str | None):
        self.checkpoint = checkpoint
        self.proposer = BatchProposer(checkpoint, device)
        self.proposer.warm_up()
        self.domain = agent_domain_of(checkpoint)


def world_of(msg: dict) -> str:
    """The world of the run an observation belongs to (the module's docstring)."""
    return "commonroad" if msg.get("fallback_domain") is not None else "synthetic"


class WorldModelService:
    def __init__(self, bus: Bus, checkpoint: str | None, device: str | None = None,
                 peers: PeerView | None = None, max_runs: int | None = None):
        """`checkpoint`: the agent of every run; None: each world's shipped agent."""
        self.bus = bus
        self.peers = peers or PeerView(bus, ("simulator",))
        self.max_runs = max_runs or env_number("L2S_WM_MAX_RUNS", MAX_RUNS, int, minimum=1)
        # run id -> its world, for the runs with state (least recently observed first)
        self.live: collections.OrderedDict = collections.OrderedDict()
        # run id -> simulator, first one wins: another simulator cannot feed or end a run
        self.owners = RunOwners(bus, 4 * self.max_runs, "observation_refused")
        paths = {w: checkpoint_for(w, checkpoint) for w in WORLDS}
        loaded: dict[str, Agent] = {}
        for path in paths.values():
            if path not in loaded:
                loaded[path] = Agent(path, device)
        self.agents = {w: loaded[p] for w, p in paths.items()}   # world -> its agent
        self.distinct_agents = list(loaded.values())   # each loaded checkpoint once
        shapes = {a.checkpoint: a.proposer.spec.shapes() for a in self.distinct_agents}
        if len({repr(sorted(v.items())) for v in shapes.values()}) > 1:
            raise ValueError(f"the agents read different observations: {shapes}")
        self.obs_shapes = next(iter(shapes.values()))
        self.queue: queue.Queue = queue.Queue()
        self.finished = _RecentSet(4096)
        bus.subscribe(run_keys()["observation"], self.on_observation, "observation")
        bus.subscribe(run_keys()["result"], self.on_result, "result")
        for agent in self.distinct_agents:
            bus.log("checkpoint_loaded", checkpoint=agent.checkpoint,
                    id=agent.proposer.checkpoint_id, device=str(agent.proposer.device),
                    agent_domain=agent.domain,
                    worlds=[w for w, a in self.agents.items() if a is agent])

    @property
    def proposer(self) -> BatchProposer:
        """The synthetic suite's agent's proposer (the only one when a checkpoint is named)."""
        return self.agents["synthetic"].proposer

    def on_observation(self, key: str, msg: dict) -> None:
        # one malformed observation must not fail a whole batch: refused here, alone
        messages.read_observation_features(msg, self.obs_shapes)
        run_id, _topic, sim = run_key_parts(key)
        # the key's sender chunk is bound to the publishing user on a secure bus
        # (l2s/net/acl.py); the message must name the same simulator
        if sim != str(msg.get("simulator")) or run_id != str(msg["run_id"]):
            return self._refuse(sim, run_id, "sender, simulator or run id do not match")
        if sim not in self.peers.alive("simulator"):
            return self._refuse(sim, run_id, "not a live simulator")
        if not needs_goal(str(msg["setting"])) or run_id in self.finished:
            return
        owner = self.owners.claim(run_id, sim)
        if owner != sim:
            return self._refuse(sim, run_id, f"run {run_id} is {owner}'s")
        msg["_received"] = time.time()
        self.queue.put(("obs", msg))

    def on_result(self, key: str, msg: dict) -> None:
        """Only the run's own simulator ends its state (a forged result would reset it)."""
        run_id, _topic, sim = run_key_parts(key)
        messages.read_result(msg)
        owner = self.owners.owner(run_id)
        if owner is None:
            return                    # no state held for it
        if owner != sim or run_id != str(msg["run_id"]):
            return self._refuse(sim, run_id, f"result for {owner}'s run")
        self.owners.release(run_id)
        self.queue.put(("done", msg))

    def _refuse(self, sim: str, run_id: str, reason: str) -> None:
        self.owners.refuse(run_id, sim, reason)

    def run_forever(self) -> None:
        while not self.bus.stop.is_set():
            try:
                first = self.queue.get(timeout=0.05)
            except queue.Empty:
                continue
            items = [first]
            while len(items) < MAX_BATCH:
                try:
                    items.append(self.queue.get_nowait())
                except queue.Empty:
                    break
            done = {str(m.get("run_id")) for kind, m in items if kind == "done"}
            batch = [m for kind, m in items if kind == "obs" and str(m["run_id"]) not in done]
            if batch:
                try:
                    self._propose(batch)
                except Exception as exc:
                    self.bus.log("inference_error", level="error",
                                 error=f"{type(exc).__name__}: {exc}")
            for run_id in done:          # after the batch, so no late observation revives it
                try:
                    for agent in self.distinct_agents:
                        agent.proposer.drop(run_id)
                    self.live.pop(run_id, None)
                    self.finished.add(run_id)
                    self.bus.forget_publishers(f"l2s/run/{run_id}/")
                except Exception as exc:   # never the end of the worker
                    self.bus.log("worker_error", level="error", run_id=run_id,
                                 error=f"{type(exc).__name__}: {exc}")

    def _propose(self, batch: list[dict]) -> None:
        """One forward pass per agent over its runs' observations. A run keeps the world
        (and so the agent and its recurrent state) of its first observation; the live set is
        marked and bounded once, after every pass, so one agent's runs of this batch are
        never dropped for the other's; one agent's failure leaves the other's goals."""
        by_agent: dict[int, tuple[Agent, list[dict]]] = {}
        for msg in batch:
            world = self.live.get(str(msg["run_id"])) or world_of(msg)
            msg["_world"] = world
            agent = self.agents[world]
            by_agent.setdefault(id(agent), (agent, []))[1].append(msg)
        for agent, msgs in by_agent.values():
            try:
                self._propose_with(agent, msgs)
            except Exception as exc:
                self.bus.log("inference_error", level="error", checkpoint=agent.checkpoint,
                             error=f"{type(exc).__name__}: {exc}")
        for msg in batch:
            self.live[str(msg["run_id"])] = msg["_world"]
            self.live.move_to_end(str(msg["run_id"]))
        while len(self.live) > self.max_runs:
            old, _ = self.live.popitem(last=False)
            for other in self.distinct_agents:
                other.proposer.drop(old)
            self.bus.log("run_state_dropped", level="warning", run_id=old,
                         reason=f"more than L2S_WM_MAX_RUNS={self.max_runs} live runs")

    def _propose_with(self, agent: Agent, batch: list[dict]) -> None:
        """One forward pass of `agent` over its observations of the batch."""
        t0 = time.perf_counter()
        goals = agent.proposer.propose(
            [str(m["run_id"]) for m in batch],
            [{k: np.asarray(m["obs"][k]) for k in OBS_KEYS} for m in batch],
            [bool(m["is_first"]) for m in batch])
        ms = (time.perf_counter() - t0) * 1e3
        for msg, goal in zip(batch, goals):
            self.bus.publish(run_keys(str(msg["run_id"]), self.bus.replica)["goal"], messages.goal(
                run_id=msg["run_id"], cycle=msg["cycle"], planner=msg["planner"], goal=goal,
                checkpoint=agent.proposer.checkpoint_id, batch=len(batch),
                inference_ms=round(ms, 3), received_at=msg["_received"], sent_at=time.time(),
                agent_domain=agent.domain))


def main() -> None:
    run_service("world_model",
                lambda bus: WorldModelService(bus, os.environ.get("L2S_CHECKPOINT") or None,
                                              os.environ.get("L2S_DEVICE") or None),
                lambda: set_torch_threads(env_number("L2S_TORCH_THREADS", 1, int, minimum=1)))
