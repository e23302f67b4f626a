"""Integration: the four services as real processes over real Zenoh on loopback."""
import contextlib
import json
import signal
import socket
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from l2s.net import wire
from l2s.net.bus import Bus, BusSettings, run_keys, sim_keys
from l2s.net.stack import Stack
from l2s.planner.planner import Planner
from l2s.sim.episode import EpisodeConfig
from l2s.sim.evaluate import run_episode, suite_rng
from l2s.sim.generator import generate_scenario
from l2s.sim.metrics import aggregate

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO / "checkpoints" / "default"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_stack(tmp, **kw) -> Stack:
    return Stack(zenoh_port=free_port(), http_port=free_port(), db_path=str(tmp / "l2s.db"),
                 log_dir=str(tmp / "logs"), checkpoint=str(CHECKPOINT), **kw)


@contextlib.contextmanager
def running_stack(tmp, timeout: float = 120, **kw):
    """A started stack, ready (every service listed), stopped however the block ends."""
    st = make_stack(tmp, **kw).start()
    try:
        st.wait_ready(timeout=timeout)
        yield st
    finally:
        st.stop()


def wait_run(url, run_id, timeout=60.0) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = httpx.get(f"{url}/runs/{run_id}", timeout=10).json()
        if r["status"] in ("finished", "failed"):
            return r
        time.sleep(0.2)
    raise TimeoutError(f"run {run_id} not done after {timeout} s: {r['status']}")


def wait_suite(url, suite_id, timeout=240.0) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            st = httpx.get(f"{url}/suites/{suite_id}", timeout=10).json()
            if st["done"]:
                return st
        except httpx.HTTPError:
            pass                                   # the gateway may be restarting
        time.sleep(0.5)
    raise TimeoutError(f"suite {suite_id} not done after {timeout} s")


def until(condition, timeout=60.0, what="condition", every=0.1):
    """Wait for `condition()` to be truthy (its value is returned), at most `timeout` s."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    raise TimeoutError(f"{what} not reached in {timeout} s")


def wait_health(url, want, timeout=30.0) -> dict:
    """Poll /healthz until `want(health)` holds: a deadline on the condition, not a sleep."""
    deadline, health = time.time() + timeout, None
    while time.time() < deadline:
        try:
            health = httpx.get(f"{url}/healthz", timeout=5).json()
            if want(health):
                return health
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise TimeoutError(f"/healthz never satisfied the condition in {timeout} s; last: {health}")


def submit(url, setting, index, suite="test", seed=0) -> str:
    r = httpx.post(f"{url}/scenarios", json={"setting": setting, "scenario": {
        "suite": suite, "seed": seed, "index": index}}, timeout=30)
    assert r.status_code == 202, r.text
    return r.json()["run_id"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with running_stack(tmp_path_factory.mktemp("stack")) as st:
        yield st


def test_posted_scenario_matches_in_process_eval(stack):
    run = wait_run(stack.url, submit(stack.url, "B125", 3))
    ref = run_episode(generate_scenario("test", 0, 3), EpisodeConfig("B125"), Planner())
    assert run["status"] == "finished" and run["outcome"] == ref.outcome
    assert run["summary"]["cycles"] == len(ref.cycles) and run["deliveries"] == 1
    for key in ("x", "y", "v", "s", "d"):
        assert np.allclose(run["trajectory"][key], [r[key] for r in ref.ego_log], atol=1e-9), key
    cycles = httpx.get(f"{stack.url}/runs/{run['id']}/cycles").json()
    assert len(cycles) == len(ref.cycles) and all("loop_ms" in c for c in cycles)


def test_a_commonroad_upload_gets_commonroads_verdict_through_the_stack(stack):
    """HTTP upload -> simulator -> planner -> result: CommonRoad's verdict in the summary,
    the same as the in-process run's."""
    from l2s.sim.commonroad_io import load_commonroad
    from l2s.sim.evaluate import commonroad_fields

    path = Path(__file__).resolve().parents[2] / "shared/scenarios/commonroad/DEU_Lohmar-65_1_T-1.xml"
    r = httpx.post(f"{stack.url}/scenarios", json={"setting": "B125", "scenario": {
        "commonroad_xml": path.read_text(), "name": path.name}}, timeout=30)
    assert r.status_code == 202, r.text
    run = wait_run(stack.url, r.json()["run_id"], timeout=180)
    ref = run_episode(load_commonroad(str(path)), EpisodeConfig("B125"), Planner())
    want = commonroad_fields(ref)
    assert run["outcome"] == ref.outcome == "success"
    got = {k: run["summary"][k] for k in want if k != "file"}
    assert got == {k: v for k, v in want.items() if k != "file"}
    assert got["cr_solution_valid"] is True
    # the same drive, cycle by cycle: the scenario's own action domain travels with each
    # observation (l2s.sim.envelope), so the planner service samples what eval samples
    assert np.allclose(run["trajectory"]["x"], [r["x"] for r in ref.ego_log], atol=1e-6)


HIGHWAY = Path(__file__).resolve().parents[2] / "shared/scenarios/commonroad-pool/DEU_A9-2_1_T-1.xml"


def _rl2_upload_matches_in_process(url: str, checkpoint: Path, agent_domain: str):
    """RL2 on DEU_A9-2_1 through the stack and in-process with the same agent: the same
    drive cycle for cycle; the in-process run's episodes, for the caller's checks."""
    from l2s.sim.commonroad_io import load_commonroad
    from l2s.world_model.inference import load_proposer

    r = httpx.post(f"{url}/scenarios", json={"setting": "RL2", "scenario": {
        "commonroad_xml": HIGHWAY.read_text(), "name": HIGHWAY.name}}, timeout=30)
    assert r.status_code == 202, r.text
    run = wait_run(url, r.json()["run_id"], timeout=180)
    ref = run_episode(load_commonroad(str(HIGHWAY)),
                      EpisodeConfig("RL2", agent_domain=agent_domain), Planner(),
                      load_proposer(str(checkpoint), "cpu"))
    assert run["outcome"] == ref.outcome
    assert run["summary"]["cycles"] == len(ref.cycles)
    assert np.allclose(run["trajectory"]["x"], [r["x"] for r in ref.ego_log], atol=1e-4)
    return ref


def _with_agent_domain(tmp: Path, agent_domain: str) -> Path:
    """The shipped checkpoint's weights with its record saying `agent_domain`."""
    from l2s.world_model.checkpoints import agent_domain_of

    out = tmp / f"agent-{agent_domain}"
    out.mkdir()
    (out / "model.pt").write_bytes((CHECKPOINT / "model.pt").read_bytes())
    config = json.loads((CHECKPOINT / "config.json").read_text())
    config["env"]["agent_domain"] = agent_domain
    (out / "config.json").write_text(json.dumps(config))
    assert agent_domain_of(str(out)) == agent_domain
    return out


@pytest.mark.parametrize("agent_domain", ["paper", "scene"])
def test_an_rl_commonroad_upload_plans_in_the_agents_domain_as_in_process(tmp_path,
                                                                        agent_domain):
    """The simulator sends the problem built for an agent of the paper's domain (the scene's
    domain its second fallback); the world model's goal says where its agent proposes, and
    the planner service turns the problem so (PlanningProblem.for_agent). On DEU_A9-2_1, at
    33 m/s, a paper agent (its domain ends at 15 m/s) needs that second fallback on every one
    of its 13 cycles; a scene agent never has one. (RUS_Bicycle-9_1 served here until RL2's
    neighbourhood spread its speeds: then a paper agent there needed it no more.) The scene
    agent is the stack's default for a CommonRoad file (no checkpoint named: the world model
    serves checkpoints/real's agent), as `l2s eval` drives it."""
    from l2s.world_model.checkpoints import default_checkpoint

    if agent_domain == "paper":
        checkpoint, named = _with_agent_domain(tmp_path, agent_domain), True
    else:
        checkpoint, named = Path(default_checkpoint("commonroad")), False
    st = Stack(zenoh_port=free_port(), http_port=free_port(), db_path=str(tmp_path / "l2s.db"),
               log_dir=str(tmp_path / "logs"), checkpoint=str(checkpoint) if named else None,
               extra_env={} if named else {"L2S_CHECKPOINT": ""}).start()
    try:
        st.wait_ready(timeout=120)
        ref = _rl2_upload_matches_in_process(st.url, checkpoint, agent_domain)
    finally:
        st.stop()
    second = [c["fallback_candidates"] > 800 for c in ref.cycles]
    assert len(second) >= 2
    assert sum(second) >= 2 if agent_domain == "paper" else not any(second)


def test_random_setting_reproduces_through_the_stack(stack):
    """`random` draws from a generator seeded like a suite evaluation (seed + index), so two
    submissions and the in-process run agree."""
    a = wait_run(stack.url, submit(stack.url, "random", 5))
    b = wait_run(stack.url, submit(stack.url, "random", 5))
    config = EpisodeConfig("random")
    ref = run_episode(generate_scenario("test", 0, 5), config, Planner(), rng=suite_rng(config, 5))
    assert a["outcome"] == b["outcome"] == ref.outcome
    for run in (a, b):
        assert np.allclose(run["trajectory"]["x"], [r["x"] for r in ref.ego_log], atol=1e-9)


def test_rl_run_through_the_stack_matches_in_process(stack):
    from l2s.world_model.inference import load_proposer

    run = wait_run(stack.url, submit(stack.url, "RL2", 4))
    ref = run_episode(generate_scenario("test", 0, 4), EpisodeConfig("RL2"), Planner(),
                      load_proposer(str(CHECKPOINT), "cpu"))
    assert run["outcome"] == ref.outcome
    assert run["summary"]["cycles"] == len(ref.cycles)
    assert np.allclose(run["trajectory"]["x"], [r["x"] for r in ref.ego_log], atol=1e-4)


def test_suite_completes_and_its_table_matches_the_stored_runs(stack):
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B125", "RL2"], "suite": "test",
                                                "n": 10, "seed": 0}, timeout=30)
    assert r.status_code == 202 and r.json()["runs"] == 20
    st = wait_suite(stack.url, r.json()["suite_id"])
    assert st["total"] == 20 and st["progress"].get("finished") == 20
    runs = httpx.get(f"{stack.url}/runs", params={"suite_id": r.json()["suite_id"]}).json()
    assert len(runs) == 20
    for row in st["table"]:
        mine = [x for x in runs if x["setting"] == row["setting"]]
        details, cycles = [], []
        for brief in mine:
            d = httpx.get(f"{stack.url}/runs/{brief['id']}").json()
            assert d["deliveries"] == 1
            details.append(dict(d["summary"], outcome=d["outcome"]))
            cycles += httpx.get(f"{stack.url}/runs/{brief['id']}/cycles").json()
        # independently from the stored runs and their cycle records
        assert row["episodes"] == len(mine)
        assert row["success_rate"] == sum(x["outcome"] == "success" for x in mine) / len(mine)
        assert row["samples_per_cycle"] == round(sum(c["candidates"] for c in cycles) / len(cycles), 3)
        feasible = sum(c["counts"]["feasible"] for c in cycles)
        assert row["feasible_share"] == round(feasible / sum(c["candidates"] for c in cycles), 4)
        again = aggregate(row["setting"], details)
        for key in ("runtime_ms", "min_obstacle_distance_m"):
            assert row[key] == again[key], key
    assert {row["setting"] for row in st["table"]} == {"B125", "RL2"}


def test_malformed_messages_are_logged_and_dropped(stack):
    bus = Bus("tester", BusSettings(connect=[f"tcp/127.0.0.1:{stack.zenoh_port}"]), replica="t0")
    try:
        keys = run_keys("0" * 32, "rogue")        # a run id in the gateway's format
        for key in (keys["observation"], keys["plan"], keys["goal"], keys["scene"],
                    keys["result"]):
            for junk in (b"\xc1\xc1", b"not msgpack at all", wire.encode("ack", {"run_ids": []})):
                bus.session.put(key, junk)
        assert bus.query(sim_keys("sim0")["start"], b"\xc1garbage", timeout=3) == []
        assert bus.query(sim_keys("sim0")["ack"], wire.encode("goal", {}), timeout=3) == []
    finally:
        bus.close()
    # no process died of the junk, and every one is (still, or again after a busy moment)
    # listed: a deadline on that condition, not one look after a fixed second
    assert all(proc.poll() is None for proc in stack.procs.values())
    wait_health(stack.url, lambda h: h["status"] == "ok" and all(
        h["services"][s] for s in ("simulator", "planner", "world_model", "gateway")))
    assert wait_run(stack.url, submit(stack.url, "B125", 5))["outcome"] == "success"
    logs = "".join(p.read_text() for p in Path(stack.log_dir).glob("*.log"))
    assert "dropped_message" in logs and "Traceback" not in logs


def test_world_model_down_fails_rl_runs_clearly_and_spares_b_runs(stack):
    stack.kill("wm0", signal.SIGTERM)
    wait_health(stack.url, lambda h: not h["services"]["world_model"])
    rl = wait_run(stack.url, submit(stack.url, "RL2", 6))     # after L2S_PEER_WAIT (30 s)
    assert rl["status"] == "failed" and rl["outcome"] == "error"
    assert rl["reason"] == ("world_model unavailable: RL settings need a live world_model "
                            "(waited 30.0 s)")
    assert wait_run(stack.url, submit(stack.url, "B125", 6))["outcome"] == "success"
    stack.spawn("world_model", "wm0")
    stack.wait_ready(timeout=120)
    assert wait_run(stack.url, submit(stack.url, "RL2", 7))["status"] == "finished"


def test_planner_killed_mid_run_fails_that_run_and_restart_recovers(stack):
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B800"], "suite": "test", "n": 16,
                                                "seed": 3}, timeout=30)
    suite_id = r.json()["suite_id"]
    # the victim is the run whose plans are arriving, early in its drive (a run the simulator
    # accepted but has not begun waits for a planner instead: test_drills.py)
    planned: list[str] = []

    def on_plan(_key, msg):
        if 2 <= int(msg["cycle"]) <= 20:
            planned.append(str(msg["run_id"]))

    bus = Bus("tester", BusSettings(connect=[f"tcp/127.0.0.1:{stack.zenoh_port}"]), replica="t1")
    try:
        bus.subscribe(run_keys()["plan"], on_plan, "plan")
        until(lambda: planned, timeout=60, what="a run in flight")
        killed_at = time.time()
        stack.kill("plan0", signal.SIGKILL)
        in_flight = planned[-1]
    finally:
        bus.close()
    victim = wait_run(stack.url, in_flight, timeout=30)
    assert victim["status"] == "failed" and "planner" in victim["reason"]
    # L2S_PLAN_TIMEOUT (3 s) of the simulator's own running time: more wall time when loaded
    assert victim["finished_at"] - killed_at < 15.0
    stack.spawn("planner", "plan0")
    stack.wait_ready(timeout=120)
    wait_suite(stack.url, suite_id)
    assert wait_run(stack.url, submit(stack.url, "B125", 8))["outcome"] == "success"


def test_gateway_restart_during_a_suite_loses_no_accepted_run(stack):
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B125"], "suite": "test", "n": 20,
                                                "seed": 5}, timeout=30)
    suite_id = r.json()["suite_id"]
    until(lambda: httpx.get(f"{stack.url}/suites/{suite_id}").json()["progress"].get(
        "finished", 0) >= 2, what="two finished runs")
    stack.kill("gw0", signal.SIGKILL)
    time.sleep(2.0)                  # results produced meanwhile wait in the simulator outbox
    stack.spawn("gateway", "gw0")
    st = wait_suite(stack.url, suite_id)
    assert st["progress"] == {"finished": 20}
    runs = httpx.get(f"{stack.url}/runs", params={"suite_id": suite_id}).json()
    assert len(runs) == 20 and all(x["outcome"] not in (None, "error") for x in runs)


def test_simulator_restart_leaves_no_run_hanging(stack):
    r = httpx.post(f"{stack.url}/suites", json={"settings": ["B125"], "suite": "test", "n": 12,
                                                "seed": 11}, timeout=30)
    suite_id = r.json()["suite_id"]
    until(lambda: httpx.get(f"{stack.url}/runs", params={"suite_id": suite_id,
                                                         "status": "running"}).json(),
          what="a running run", every=0.05)
    stack.kill("sim0", signal.SIGKILL)         # same replica id comes back with no runs
    stack.spawn("simulator", "sim0")
    st = wait_suite(stack.url, suite_id, timeout=180)
    assert sum(st["progress"].values()) == 12 and set(st["progress"]) <= {"finished", "failed"}
    runs = httpx.get(f"{stack.url}/runs", params={"suite_id": suite_id}).json()
    assert sum(x["status"] == "finished" for x in runs) >= 10   # lost runs were requeued


def test_local_stack_binds_to_loopback_only(stack):
    listening = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        if state == "0A":                              # LISTEN
            ip_hex, port_hex = local.split(":")
            listening.add((ip_hex, int(port_hex, 16)))
    for port in (stack.http_port, stack.zenoh_port):
        addrs = {ip for ip, p in listening if p == port}
        assert addrs == {"0100007F"}, (port, addrs)    # 127.0.0.1


def test_scale_out_two_simulators_and_two_planners_serve_each_run_once(tmp_path):
    st = make_stack(tmp_path, simulators=2, planners=2, world_model=False).start()
    try:
        st.wait_ready(timeout=120)
        r = httpx.post(f"{st.url}/suites", json={"settings": ["B125"], "suite": "test", "n": 24,
                                                 "seed": 9}, timeout=30)
        suite = wait_suite(st.url, r.json()["suite_id"])
        assert suite["progress"] == {"finished": 24}
        runs = [httpx.get(f"{st.url}/runs/{x['id']}").json() for x in
                httpx.get(f"{st.url}/runs", params={"suite_id": r.json()["suite_id"]}).json()]
        assert len(runs) == 24 and len({x["id"] for x in runs}) == 24
        assert all(x["deliveries"] == 1 for x in runs)
        assert {x["simulator"] for x in runs} == {"sim0", "sim1"}
        assert {x["planner"] for x in runs} == {"plan0", "plan1"}
    finally:
        st.stop()


def test_api_token_guards_writes_on_the_live_stack(tmp_path):
    st = make_stack(tmp_path, world_model=False, api_token="tok").start()
    try:
        st.wait_ready(timeout=120)
        body = {"setting": "B125", "scenario": {"suite": "test", "seed": 0, "index": 1}}
        assert httpx.post(f"{st.url}/scenarios", json=body).status_code == 401
        ok = httpx.post(f"{st.url}/scenarios", json=body, headers={"Authorization": "Bearer tok"})
        assert ok.status_code == 202
        assert wait_run(st.url, ok.json()["run_id"])["outcome"] == "success"
    finally:
        st.stop()


def test_bench_stack_reports_latency_breakdown_and_both_wall_times():
    from l2s.tools.bench_stack import run

    res = run("RL2", n=2, latency_runs=1, checkpoint=str(CHECKPOINT), progress=lambda _m: None)
    lat = res["latency_one_run_at_a_time_ms"]
    assert lat["cycles"] > 10 and 0 < lat["median"] <= lat["p99"]
    seg = lat["breakdown_median_ms"]
    assert {"to_world_model", "world_model", "inference", "goal_to_planner", "planning",
            "planner_out", "apply"} <= set(seg)
    assert seg["inference"] <= seg["world_model"] + 1e-6     # inference is part of that segment
    assert res["stack"]["progress"] == {"finished": 2}
    assert res["stack"]["success_rate"] == res["in_process"]["success_rate"]
    assert res["stack"]["wall_s"] > 0 and res["in_process"]["wall_s"] > 0


def test_a_wildcard_query_gets_every_replicas_reply():
    """The gateway polls l2s/sim/*/results: each simulator's reply must arrive every time
    (Zenoh's default consolidation would keep one per key expression)."""
    from l2s.net.bus import open_router

    port = free_port()
    router = open_router([f"tcp/127.0.0.1:{port}"])
    conf = BusSettings(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
    buses = [Bus("simulator", conf, replica=f"s{i}") for i in range(3)]
    poller = Bus("gateway", conf, replica="g")
    try:
        for b in buses:
            b.queryable(sim_keys(b.replica)["results"], lambda _k, _m, r=b.replica: r.encode())
        poll = lambda: sorted(p.decode() for p in  # noqa: E731
                              poller.query(sim_keys("*")["results"], timeout=2.0))
        deadline = time.time() + 15.0          # discovery of the three peers first
        while poll() != ["s0", "s1", "s2"] and time.time() < deadline:
            time.sleep(0.2)
        for _ in range(10):                    # then every poll has every replica's reply
            assert poll() == ["s0", "s1", "s2"]
    finally:
        for b in buses + [poller]:
            b.close()
        router.close()


def test_stack_refuses_a_port_in_use_with_a_clear_error(tmp_path):
    from l2s.net.stack import StackError

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        st = Stack(zenoh_port=free_port(), http_port=port, db_path=str(tmp_path / "x.db"),
                   log_dir=str(tmp_path / "logs"))
        with pytest.raises(StackError, match=f"gateway \\(HTTP\\) port {port} .* in use"):
            st.start()
        assert not st.procs and st.router is None       # nothing was started


@pytest.mark.parametrize("service, env, message", [
    ("planner", {"L2S_GOAL_TIMEOUT": "soon"}, "L2S_GOAL_TIMEOUT='soon': expected a number"),
    ("simulator", {"L2S_SIM_CONCURRENCY": "0"}, "L2S_SIM_CONCURRENCY='0': must be"),
    ("gateway", {"L2S_PORT": "http"}, "L2S_PORT='http': expected an integer"),
    ("planner", {"L2S_REPLICA": "a/b"}, "L2S_REPLICA='a/b'"),
    ("world_model", {"L2S_CHECKPOINT": "/nonexistent"}, "no model.pt"),
])
def test_a_bad_setting_stops_the_service_with_one_clear_line(service, env, message):
    import json as _json
    import os
    import subprocess
    import sys

    full = {**os.environ, "L2S_ZENOH_MODE": "peer", "L2S_ZENOH_CONNECT": "", **env}
    proc = subprocess.run([sys.executable, "-m", f"services.{service}"], env=full, cwd=REPO,
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    failed = [_json.loads(ln) for ln in proc.stderr.splitlines()
              if '"startup_failed"' in ln]
    assert len(failed) == 1 and message in failed[0]["error"]
