"""The authenticated, access-controlled bus (l2s/net/acl.py, Stack(secure=True)): real
processes over real Zenoh on loopback, each check paired with a positive control so it
cannot pass by nothing arriving at all."""
import json
import os
import threading
import time
from pathlib import Path

import httpx
import pytest
import zenoh

from l2s.net import acl, messages, wire
from l2s.net.bus import BusSettings, SettingError, credentials_from_env, run_keys, sim_keys
from tests.test_services import running_stack, submit, until, wait_run, wait_suite

pytestmark = pytest.mark.integration


def session(stack, user=None, password=None) -> zenoh.Session:
    return zenoh.open(BusSettings(connect=[f"tcp/127.0.0.1:{stack.zenoh_port}"], user=user,
                                  password=password).config())


class Recorder:
    """Keys of the samples a subscriber got, thread-safe."""

    def __init__(self):
        self.keys: list[str] = []
        self.lock = threading.Lock()

    def __call__(self, sample):
        with self.lock:
            self.keys.append(str(sample.key_expr))

    def seen(self, part: str) -> list[str]:
        with self.lock:
            return [k for k in self.keys if part in k]


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    with running_stack(tmp_path_factory.mktemp("secure"), timeout=180, simulators=2,
                       secure=True, tools=2) as st:
        yield st


# ------------------------------------------------------------------------ no stack needed
def test_router_config_follows_the_role_table(tmp_path):
    users = [acl.User("sim0", "simulator", "sim0", "p" * 12), acl.User("t", "tool", "*", "q" * 12)]
    files = acl.write_bus_config(tmp_path / "bus", users, ["tcp/0.0.0.0:7447"],
                                 dictionary_path="/etc/l2s/users.txt")
    cfg = json.loads(files["router"].read_text())
    assert cfg["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/etc/l2s/users.txt"
    ac = cfg["access_control"]
    assert ac["enabled"] and ac["default_permission"] == "deny"
    rules = {r["id"]: r for r in ac["rules"]}
    assert rules["sim0-ingress-declare_queryable"]["key_exprs"] == [
        "l2s/sim/sim0/ack", "l2s/sim/sim0/results", "l2s/sim/sim0/scene/*", "l2s/sim/sim0/start"]
    assert rules["sim0-ingress-put"]["key_exprs"] == [       # the sender chunk is its own
        "l2s/run/*/observation/sim0", "l2s/run/*/result/sim0", "l2s/run/*/scene/sim0"]
    assert rules["sim0-ingress-declare_subscriber"]["key_exprs"] == ["l2s/run/*/plan/*"]
    tool_in = {r["messages"][0] for r in ac["rules"] if r["id"].startswith("t-ingress-")}
    assert tool_in == {"declare_subscriber"}           # read only
    assert files["dictionary"].read_text() == f"sim0:{'p' * 12}\nt:{'q' * 12}\n"
    for f in files.values():
        assert f.stat().st_mode & 0o077 == 0, f
    zenoh.Config.from_json5(files["router"].read_text())     # Zenoh accepts it
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o755)
    shared.chmod(0o1777)
    with pytest.raises(ValueError, match="shared: exists and is not a folder only its owner"):
        acl.write_bus_config(shared, users, ["tcp/0.0.0.0:7447"])
    assert shared.stat().st_mode & 0o7777 == 0o1777 and not list(shared.iterdir())
    with pytest.raises(ValueError, match="role 'admin'"):
        acl.User("x", "admin", "*", "p" * 12)
    with pytest.raises(ValueError, match="password"):
        acl.User("x", "tool", "*", "a:b")


def test_credentials_come_from_env_or_a_file_and_stay_out_of_repr(tmp_path, monkeypatch):
    pw = tmp_path / "pw"
    pw.write_text("s3cret-password\n")
    monkeypatch.setenv("L2S_ZENOH_USER", "sim0")
    monkeypatch.setenv("L2S_ZENOH_PASSWORD_FILE", str(pw))
    assert credentials_from_env() == ("sim0", "s3cret-password")
    settings = BusSettings.from_env()
    assert "s3cret" not in repr(settings) and settings.user == "sim0"
    monkeypatch.setenv("L2S_ZENOH_PASSWORD_FILE", str(tmp_path / "missing"))
    with pytest.raises(SettingError, match="L2S_ZENOH_PASSWORD_FILE=.*cannot read"):
        credentials_from_env()
    monkeypatch.delenv("L2S_ZENOH_PASSWORD_FILE")
    with pytest.raises(SettingError, match="L2S_ZENOH_USER='sim0': no password"):
        credentials_from_env()
    monkeypatch.delenv("L2S_ZENOH_USER")
    monkeypatch.setenv("L2S_ZENOH_PASSWORD", "x")
    with pytest.raises(SettingError, match="L2S_ZENOH_USER is not"):
        credentials_from_env()


# --------------------------------------------------------------------------- secure stack
def test_a_suite_completes_on_the_secure_stack(secure):
    assert secure.zenoh_mode == "client"
    r = httpx.post(f"{secure.url}/suites", json={"settings": ["B125", "RL2"], "suite": "test",
                                                 "n": 3, "seed": 2}, timeout=30)
    st = wait_suite(secure.url, r.json()["suite_id"], timeout=300)
    assert st["progress"] == {"finished": 6}, st["progress"]
    logs = "".join(p.read_text() for p in Path(secure.log_dir).glob("*.log"))
    for user in secure.users.values():       # passwords are never logged
        assert user.password not in logs


def test_sessions_without_or_with_wrong_credentials_are_refused(secure):
    name, password = secure.credentials("sim0")
    for user, pw in ((None, None), (name, password + "x"), ("nobody", "whatever-pw"),
                     ("tool0", password)):
        with pytest.raises(zenoh.ZError):
            session(secure, user, pw).close()
    session(secure, *secure.credentials("tool0")).close()      # the right ones work


def test_wrong_roles_cannot_publish_plans_results_goals_nor_pose_as_simulator(secure):
    """A listener (tool1, read-only) sees real run traffic, but none of what tool0, the
    world model's and the planner's users send outside their roles."""
    got = Recorder()
    listener = session(secure, *secure.credentials("tool1"))
    forgers = {u: session(secure, *secure.credentials(u)) for u in ("tool0", "wm0", "plan0")}
    captured = Recorder()
    try:
        listener.declare_subscriber("l2s/run/**", got)
        for u, s in forgers.items():     # would capture runs and scene queries if allowed
            for key in (sim_keys("sim0")["start"], sim_keys("sim0")["results"],
                        f"{sim_keys('sim0')['scene']}/*", sim_keys(f"rogue-{u}")["start"]):
                s.declare_queryable(key, captured)
            s.liveliness().declare_token(f"l2s/alive/simulator/rogue-{u}")
        forged = {"tool0": ("plan", "result", "goal", "observation"), "wm0": ("plan", "result"),
                  "plan0": ("result", "goal", "observation")}
        real = submit(secure.url, "RL2", 1)
        until(lambda: got.seen(f"{real}/plan"), timeout=60, what="the real run's plans")
        fake = {u: f"{0xf0 + i:032x}" for i, u in enumerate(forged)}   # run ids no run has
        for u, kinds in forged.items():
            for kind in kinds:
                for sender in (u, "sim0", "plan0", "wm0"):      # own name and others'
                    forgers[u].put(run_keys(fake[u], sender)[kind],
                                   wire.encode(kind, {"run_id": "x"}))
                    forgers[u].put(run_keys(real, sender)[kind],
                                   wire.encode(kind, {"run_id": real}))
        done = wait_run(secure.url, real, timeout=120)
        assert done["status"] == "finished" and done["outcome"] != "error", done
        assert done["simulator"] in ("sim0", "sim1")
        # the listener got the real run's messages through the router, none of the forged
        assert got.seen(f"{real}/observation") and got.seen(f"{real}/result")
        assert all(got.seen(fake[u]) == [] for u in forged)
        assert len(got.seen(f"{real}/result")) == 1
        health = httpx.get(f"{secure.url}/healthz", timeout=10).json()
        assert health["services"]["simulator"] == ["sim0", "sim1"], health
        assert captured.keys == []            # no start or scene query reached a rogue queryable
    finally:
        for s in [listener, *forgers.values()]:
            s.close()


def test_a_result_from_a_simulator_the_run_was_not_dispatched_to_is_not_stored(secure):
    """sim1's user answers the gateway's outbox poll for a run running on sim0: under its
    own key (the gateway refuses it: not dispatched there) and under sim0's key (the router
    refuses the queryable: sim1 may not declare it)."""
    secure.kill("sim1")
    until(lambda: httpx.get(f"{secure.url}/healthz", timeout=10).json()["services"]
          ["simulator"] == ["sim0"], timeout=60, what="sim1 withdrawn")
    run_id = submit(secure.url, "B800", 4)
    until(lambda: httpx.get(f"{secure.url}/runs/{run_id}", timeout=10).json()["status"]
          == "running", timeout=60, what="the run dispatched")
    assert httpx.get(f"{secure.url}/runs/{run_id}", timeout=10).json()["simulator"] == "sim0"
    asked = {"own": 0, "sim0": 0}

    def forged(who: str, simulator: str):
        def reply(query):
            asked[who] += 1
            body = messages.result_body(
                run_id=run_id, simulator=simulator, planner="plan0", setting="B800",
                scenario="forged", outcome="collision", reason="forged", cycles=[],
                summary={}, trajectory={}, started_at=time.time(), finished_at=time.time())
            query.reply(sim_keys(simulator)["results"],
                        messages.results(simulator=simulator, results=[body]))
        return reply

    asked["alone"] = 0
    rogue = session(secure, *secure.credentials("sim1"))
    alone = session(secure, *secure.credentials("sim1"))
    try:
        rogue.declare_queryable(sim_keys("sim1")["results"], forged("own", "sim1"))
        # a poll routed to this session for its own key reaches this one too (inside the
        # session), but its reply under sim0's key is refused by the router
        rogue.declare_queryable(sim_keys("sim0")["results"], forged("sim0", "sim0"))
        # declared alone, it never gets a poll: the router refused the declaration
        alone.declare_queryable(sim_keys("sim0")["results"], forged("alone", "sim0"))
        until(lambda: asked["own"] >= 3 and asked["sim0"] >= 3, timeout=30,
              what="the gateway polling the rogue")
        done = wait_run(secure.url, run_id, timeout=120)
    finally:
        rogue.close()
        alone.close()
    assert asked["alone"] == 0
    assert done["simulator"] == "sim0" and done["scenario_name"] != "forged", done
    assert done["outcome"] != "collision" and done["reason"] != "forged", done
    assert done["deliveries"] == 1
    gw = (Path(secure.log_dir) / "gw0.log").read_text()
    assert f'"event": "result_refused", "run_id": "{run_id}", "simulator": "sim1"' in gw
    secure.spawn("simulator", "sim1")
    secure.wait_ready(timeout=120)


def test_another_simulators_run_can_be_neither_fed_nor_ended(secure):
    """The per-run gap: a logged-in simulator publishes an observation and a result for a run
    of the other simulator. Under the victim's sender name the router refuses them (the
    listener never sees them); under its own name the planner and the world model refuse
    them (first one wins), so the run keeps its state and finishes normally."""
    got = Recorder()
    listener = session(secure, *secure.credentials("tool1"))
    try:
        listener.declare_subscriber("l2s/run/**", got)
        run_id = submit(secure.url, "RL2", 5)
        until(lambda: got.seen(f"{run_id}/plan"), timeout=60, what="the run's first plans")
        run = httpx.get(f"{secure.url}/runs/{run_id}", timeout=10).json()
        victim = run["simulator"]
        rogue_name = "sim1" if victim == "sim0" else "sim0"
        rogue = session(secure, *secure.credentials(rogue_name))
        try:
            for sender, simulator in ((victim, victim), (rogue_name, victim),
                                      (rogue_name, rogue_name)):
                keys = run_keys(run_id, sender)
                rogue.put(keys["observation"], wire.encode("observation", {
                    "run_id": run_id, "planner": run["planner"], "simulator": simulator,
                    "cycle": 1}))
                rogue.put(keys["result"], messages.result(
                    run_id=run_id, simulator=simulator, planner=run["planner"],
                    setting="RL2", scenario="forged", outcome="collision", reason="forged",
                    cycles=[], summary={}, trajectory={}, started_at=time.time(),
                    finished_at=time.time()))
        finally:
            rogue.close()
        done = wait_run(secure.url, run_id, timeout=180)
    finally:
        listener.close()
    assert done["status"] == "finished" and done["outcome"] != "error", done
    assert done["reason"] != "forged"
    assert len(got.seen(f"{run_id}/result/{victim}")) == 1, "a forged result under the victim"
    assert got.seen(f"{run_id}/result/{rogue_name}")       # the positive control: it went out
    logs = {r: (Path(secure.log_dir) / f"{r}.log").read_text() for r in ("plan0", "wm0")}
    for r in ("plan0", "wm0"):
        assert f'"run_id": "{run_id}", "sender": "{rogue_name}"' in logs[r] or \
            f'"simulator": "{rogue_name}", "run_id": "{run_id}"' in logs[r], r


def test_l2s_up_secure_refuses_sessions_without_credentials(tmp_path):
    """The entry point itself: `l2s up --secure` serves, a bare session is refused, Ctrl-C
    stops it cleanly."""
    import os
    import signal
    import subprocess
    import sys

    from tests.test_services import CHECKPOINT, free_port

    port, zport = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "l2s.cli", "up", "--secure", "--port",
                             str(port), "--zenoh-port", str(zport), "--db", str(tmp_path / "x.db"),
                             "--logs", str(tmp_path / "logs"), "--checkpoint", str(CHECKPOINT)],
                            cwd=str(Path(__file__).resolve().parents[1]),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={k: v for k, v in os.environ.items() if not k.startswith("L2S_")})
    try:
        def up():
            assert proc.poll() is None, proc.stdout.read()
            try:
                return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=3).json()[
                    "services"]["simulator"]
            except (httpx.HTTPError, ValueError):
                return None

        until(up, timeout=240, what="l2s up --secure serving", every=0.5)
        bare = BusSettings(connect=[f"tcp/127.0.0.1:{zport}"]).config()
        with pytest.raises(zenoh.ZError):
            zenoh.open(bare).close()
        logs = "".join(p.read_text() for p in (tmp_path / "logs").glob("*.log"))
        assert '"mode": "client"' in logs and '"user": "sim0"' in logs
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-2000:]


def test_bus_config_cli_writes_router_config_and_passwords(tmp_path):
    from l2s.cli import main

    out = tmp_path / "bus"
    assert main(["bus-config", "--out", str(out),
                 "--listen", "tcp/0.0.0.0:7447", "--dictionary-path", "/run/l2s/users.txt"]) == 0
    cfg = json.loads((out / "router.json5").read_text())
    users = {s["usernames"][0] for s in cfg["access_control"]["subjects"]}
    assert users == {"simulator", "planner", "world_model", "gateway", "tool"}
    assert (out / "simulator.password").stat().st_mode & 0o077 == 0
    assert cfg["listen"]["endpoints"] == ["tcp/0.0.0.0:7447"]


def test_bus_config_gives_the_files_to_the_containers_user(tmp_path):
    """compose mounts them read-only into containers that run as uid 1000 (make bus-secrets)."""
    from l2s.cli import main

    out = tmp_path / "bus"
    code = main(["bus-config", "--out", str(out), "--owner", "1000"])
    if os.getuid() != 0:
        assert code != 0            # a clear CliError, never a half-written folder in use
        return
    assert code == 0
    for path in (out, out / "router.json5", out / "users.txt", out / "gateway.password"):
        st = path.stat()
        assert st.st_uid == 1000 and st.st_mode & 0o077 == 0, path


def test_world_model_keeps_state_only_for_live_simulators_runs_and_bounded():
    """Observations naming no live simulator are refused; beyond max_runs the least recently
    observed run's recurrent state is dropped (20,000 forged run ids cannot grow it)."""
    import numpy as np

    from l2s.core.observation_spec import OBS_KEYS
    from l2s.world_model.checkpoints import DEFAULT_CHECKPOINT
    from services.world_model.service import WorldModelService

    class QuietBus:
        replica = "wm-test"

        def __getattr__(self, _name):
            return lambda *a, **k: None

    class Peers:
        alive = staticmethod(lambda service: ["sim0"] if service == "simulator" else [])

    svc = WorldModelService(QuietBus(), DEFAULT_CHECKPOINT, "cpu", peers=Peers(), max_runs=3)
    obs = {k: svc.proposer.spec.zeros(k) for k in OBS_KEYS}

    def msg(run_id, simulator="sim0"):
        return {"run_id": run_id, "cycle": 0, "setting": "RL2", "planner": "p", "t": 0.0,
                "simulator": simulator, "is_first": True, "obs": obs}

    def observe(m, sender=None):
        svc.on_observation(run_keys(m["run_id"], sender or m["simulator"])["observation"], m)

    rid = [f"{i:032x}" for i in range(7)]           # run ids in the gateway's format
    observe(msg(rid[6], simulator="rogue"))
    observe(msg(rid[6]), sender="rogue")            # the key's sender must be the simulator
    assert svc.queue.empty()
    for i in range(6):
        observe(msg(rid[i]))
    batch = [svc.queue.get_nowait()[1] for _ in range(6)]
    svc._propose(batch[:4])
    svc._propose(batch[4:])
    assert set(svc.proposer.states) == {rid[3], rid[4], rid[5]} == set(svc.live)
    assert np.isfinite(svc.proposer.states[rid[5]]["h"].numpy()).all()
    # first one wins: another simulator can neither feed r5 nor end it
    observe(msg(rid[5], simulator="sim1"))
    svc.on_result(run_keys(rid[5], "sim1")["result"], {"run_id": rid[5], "simulator": "sim1"})
    assert svc.queue.empty()
    svc.on_result(run_keys(rid[5], "sim0")["result"], {"run_id": rid[5], "simulator": "sim0"})
    assert svc.queue.get_nowait() == ("done", {"run_id": rid[5], "simulator": "sim0"})


def test_simulator_applies_plans_only_under_its_assigned_planners_key():
    """The `planner` field is the publisher's word; the key's sender chunk is the router's
    (bound to the user on a secure bus): both must name the planner the run was given to."""
    from services.simulator.service import Run, SimulatorService

    class QuietBus:
        replica = "sim-test"

        def __getattr__(self, _name):
            return lambda *a, **k: None

    class Peers:
        alive = staticmethod(lambda service: [])

    svc = SimulatorService(QuietBus(), peers=Peers())
    r1, r2 = "1" * 32, "2" * 32
    svc.runs[r1] = Run(r1, None, "B125", planner="plan0")
    plan = wire.decode(messages.plan(run_id=r1, cycle=3, planner="plan0", error="x"))
    svc.on_plan(run_keys(r1, "plan1")["plan"], plan)        # plan1 writing plan0's name
    svc.on_plan(run_keys(r2, "plan0")["plan"], plan)        # under another run's key
    assert svc.events.empty() and svc.runs[r1].plan_queued == -1
    svc.on_plan(run_keys(r1, "plan0")["plan"], plan)
    assert svc.events.get_nowait()[0] == "plan" and svc.runs[r1].plan_queued == 3
