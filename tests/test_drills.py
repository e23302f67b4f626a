"""Fault drills over real processes (docs/services.md, "Behaviour under faults"): liveliness
that tells the truth, stalls and restarts that cost no run that had not started, a router
outage reported and survived. Every wait is a deadline on a condition; the only fixed
sleeps are the faults themselves (a stall lasts 10 s)."""
import signal
import time

import httpx
import pytest
from test_services import make_stack, submit, until, wait_health, wait_run, wait_suite

from l2s.net.peers import PeerView
from l2s.tools.busy import Busy

pytestmark = pytest.mark.integration
SERVICES = ("simulator", "planner", "world_model", "gateway")
EXPECTED = {"simulator": ["sim0"], "planner": ["plan0"], "world_model": ["wm0"],
            "gateway": ["gw0"]}


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    # L2S_PEER_WAIT bounds how long a restart may take; the drill restarts at once, but
    # starting a process on a machine as loaded as CI can be (load average 12-15 on 2 cores)
    # took 25-50 s, so the drill's bound is larger than the 30 s default
    st = make_stack(tmp_path_factory.mktemp("drills"),
                    extra_env={"L2S_PEER_WAIT": "120"}).start()
    try:
        st.wait_ready(timeout=120)
        yield st
    finally:
        st.stop()


def runs_of(url, suite_id):
    return httpx.get(f"{url}/runs", params={"suite_id": suite_id, "limit": 1000},
                     timeout=10).json()


def test_healthz_is_right_in_100_of_100_polls_on_an_idle_stack(stack):
    wait_health(stack.url, lambda h: h["services"] == EXPECTED)
    wrong = []
    with httpx.Client(timeout=5) as http:
        for _ in range(100):
            h = http.get(f"{stack.url}/healthz").json()
            if h["status"] != "ok" or h["services"] != EXPECTED or h["bus"] != "ok":
                wrong.append(h)
            time.sleep(0.02)
    assert wrong == []


def test_a_planner_restarted_within_3_s_costs_no_run_that_had_not_started(stack):
    wait_health(stack.url, lambda h: h["status"] == "ok")
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B125"], "suite": "test", "n": 30,
                                                "seed": 21}, timeout=30)
    suite_id = r.json()["suite_id"]
    until(lambda: sum(x["status"] == "finished" for x in runs_of(stack.url, suite_id)) >= 2,
          what="two finished runs")
    # every run that can be in flight is one the gateway has handed to the simulator
    handed = {x["id"] for x in runs_of(stack.url, suite_id) if x["status"] == "running"}
    down = time.time()
    stack.kill("plan0", signal.SIGKILL)
    stack.spawn("planner", "plan0")
    wait_health(stack.url, lambda h: h["services"]["planner"] == ["plan0"], timeout=60)
    st = wait_suite(stack.url, suite_id)
    runs = runs_of(stack.url, suite_id)
    failed = [x for x in runs if x["status"] == "failed"]
    assert len(runs) == 30 and st["total"] == 30
    reasons = {x["id"]: httpx.get(f"{stack.url}/runs/{x['id']}").json()["reason"] for x in failed}
    late = {i: r for i, r in reasons.items() if i not in handed}
    assert not late, f"runs that had not started failed: {late}"
    for reason in reasons.values():        # in flight when the planner died: it is named
        assert "planner plan0" in reason, reasons
    finished = [x for x in runs if x["status"] == "finished"]
    assert any(x["finished_at"] > down + 3 for x in finished)   # work went on after it


def test_a_frozen_simulator_that_wakes_blames_no_planner(stack):
    """SIGSTOP the simulator mid-suite for 5 s: its plan deadlines count its own running
    time, so no run fails with `no plan from planner` when it wakes."""
    wait_health(stack.url, lambda h: h["status"] == "ok")
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B125"], "suite": "test", "n": 12,
                                                "seed": 23}, timeout=30)
    suite_id = r.json()["suite_id"]
    until(lambda: any(x["status"] == "running" for x in runs_of(stack.url, suite_id)),
          what="a running run", every=0.05)
    stack.procs["sim0"].send_signal(signal.SIGSTOP)
    time.sleep(5.0)                                   # the fault: a 5 s freeze
    stack.procs["sim0"].send_signal(signal.SIGCONT)
    st = wait_suite(stack.url, suite_id)
    reasons = [httpx.get(f"{stack.url}/runs/{x['id']}").json()["reason"]
               for x in runs_of(stack.url, suite_id) if x["status"] == "failed"]
    assert st["progress"] == {"finished": 12}, reasons


def test_an_observation_whose_scene_a_frozen_simulator_cannot_send_waits_for_it():
    """The drill above, in one cycle: the observation overtook its scene and the simulator,
    frozen, answers no scene query. The planner must park the cycle until the pushed scene
    arrives, not fail the run ("no scene for run ... from simulator sim0")."""
    import threading
    from pathlib import Path

    from l2s.net import wire
    from services.planner.service import PlannerService, _stamp

    examples = Path(__file__).resolve().parents[1] / "proto" / "examples"
    scene = wire.decode((examples / "scene.msgpack").read_bytes(), "scene")
    obs = wire.decode((examples / "observation.msgpack").read_bytes(), "observation")

    class FrozenSimulatorBus:
        replica = "plan0"

        def __init__(self):
            self.stop, self.published, self.logged = threading.Event(), [], []

        def query(self, *_a, **_k):
            return []                                  # the simulator does not answer

        def publish(self, key, payload):
            self.published.append((key, wire.decode(payload)))

        def log(self, event, **_k):
            self.logged.append(event)

        def __getattr__(self, _name):
            return lambda *a, **k: None

    bus = FrozenSimulatorBus()
    svc = PlannerService(bus, peers=PeerView(bus, ("world_model",), reconcile_s=0))
    worker = threading.Thread(target=svc.run_forever, daemon=True)
    worker.start()
    try:
        svc.events.put(("obs", _stamp(obs)))
        until(lambda: "scene_awaited" in bus.logged, timeout=30, what="the parked cycle")
        assert bus.published == []                     # no error plan: the run goes on
        svc.events.put(("scene", scene))               # the pushed scene, when it wakes
        until(lambda: bus.published, timeout=30, what="the plan")
    finally:
        bus.stop.set()
        worker.join(timeout=10)
    key, plan = bus.published[0]
    assert key.endswith("/plan/plan0") and plan.get("error") is None, plan.get("error")
    assert len(plan["trajectory"]["x"]) == 31
    assert plan["cycle"] == obs["cycle"] and plan["run_id"] == obs["run_id"]


def test_a_world_model_stalled_10_s_under_load_serves_rl_runs_again_within_10_s(stack):
    wait_health(stack.url, lambda h: h["status"] == "ok")
    assert wait_run(stack.url, submit(stack.url, "RL2", 11))["status"] == "finished"
    with Busy(2) as spinners:
        spinners.resume()                             # both cores taken by other work
        stack.procs["wm0"].send_signal(signal.SIGSTOP)
        time.sleep(10.0)                              # the fault: a 10 s stall
        stack.procs["wm0"].send_signal(signal.SIGCONT)
        woke = time.time()
        outcomes = []
        while True:                                   # one RL run after another
            submitted = time.time() - woke
            run = wait_run(stack.url, submit(stack.url, "RL2", 12 + len(outcomes)), timeout=90)
            outcomes.append((round(submitted, 1), run["status"], run["reason"]))
            if run["status"] == "finished" or submitted > 10.0:
                break
    assert outcomes[-1][1] == "finished" and outcomes[-1][0] <= 10.0, outcomes
    for i in range(2):                                # and it stays usable, no restart
        assert wait_run(stack.url, submit(stack.url, "RL2", 30 + i))["status"] == "finished"
    assert stack.procs["wm0"].poll() is None


def test_a_router_outage_is_degraded_within_5_s_and_the_stack_recovers(stack):
    wait_health(stack.url, lambda h: h["status"] == "ok")
    stack.stop_router()
    gone = time.time()
    try:
        h = wait_health(stack.url, lambda h: h["status"] == "degraded", timeout=5.0)
        assert h["bus"].startswith("no router connected")
        assert time.time() - gone <= 5.0
    finally:
        stack.start_router()
    wait_health(stack.url, lambda h: h["status"] == "ok" and h["services"] == EXPECTED,
                timeout=60)
    assert wait_run(stack.url, submit(stack.url, "RL2", 40))["status"] == "finished"


def test_the_soak_bench_counts_every_run_and_reads_each_services_memory():
    from l2s.tools.bench_soak import run

    res = run(n=4, concurrency=2, progress=lambda _m: None)
    assert (res["accepted"], res["lost"], res["stuck"], res["duplicated"]) == (4, 0, 0, 0)
    assert res["finished"] + res["failed"] == 4 and res["ok"] is True
    assert set(res["memory_mib"]) == {"sim0", "plan0", "wm0", "gw0"}
    assert all(m["start"] > 0 and m["end"] > 0 for m in res["memory_mib"].values())


def test_a_world_model_that_stays_alive_is_waited_for_one_that_left_is_not():
    """Past the goal timeout an RL cycle is answered with an error only when no world model
    has stayed alive since the cycle began; a live, slow one gets up to the goal patience."""
    import threading
    from pathlib import Path

    from l2s.net import wire
    from services.planner.service import PlannerService, _stamp

    examples = Path(__file__).resolve().parents[1] / "proto" / "examples"
    obs = wire.decode((examples / "observation.msgpack").read_bytes(), "observation")
    obs["setting"] = "RL2"                             # waits for the world model's goal

    class Bus:
        replica = "plan0"

        def __init__(self):
            self.stop, self.published, self.watchers = threading.Event(), [], {}

        def watch_alive(self, service, callback):
            self.watchers[service] = callback

        def alive(self, *_a, **_k):
            return []

        def publish(self, key, payload):
            self.published.append(wire.decode(payload))

        def __getattr__(self, _name):
            return lambda *a, **k: None

    bus = Bus()
    svc = PlannerService(bus, goal_timeout=1.5, goal_patience=20.0,
                         peers=PeerView(bus, ("world_model",), reconcile_s=0))
    bus.watchers["world_model"]("wm0", True)
    svc._on_observation(_stamp(dict(obs)))
    (slot,) = svc.pending.values()
    slot["deadline"] -= 5.0                            # 5 s without a goal, wm0 alive
    svc._expire()
    assert svc.pending and not bus.published
    slot["deadline"] -= 20.0                           # past the patience
    svc._expire()
    assert not svc.pending and bus.published[0]["error"] == (
        "no goal from world_model within 20.0 s although it is alive "
        "(world model overloaded or stuck)")
    obs2 = dict(obs, cycle=obs["cycle"] + 1)
    svc._on_observation(_stamp(obs2))
    bus.watchers["world_model"]("wm0", False)          # it left
    (slot,) = svc.pending.values()
    slot["deadline"] -= 5.0
    svc._expire()
    assert bus.published[1]["error"] == ("no goal from world_model within 1.5 s "
                                         "(world_model unavailable)")
