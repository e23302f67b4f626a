import numpy as np
import pytest
import torch

from l2s.sim import observation as om
from l2s.world_model.build import build
from l2s.world_model.config import WMConfig
from l2s.world_model.device import select_device, to_torch
from l2s.world_model.nets import TwoHot, symexp, symlog
from l2s.world_model.replay import FIELDS, Replay
from l2s.world_model.sets import (SORT_KEYS, SetDecoder, SetEncoder, canonical_order)

TINY = WMConfig(hidden=32, deter=32, stoch=4, classes=4, set_embed=16, batch=4, seq=8,
                horizon=5, imag_starts=16, envs=2)


def fake_replay(n=200, seed=0):
    rng = np.random.default_rng(seed)
    rep = Replay(2, 1000, seed)
    for s in range(2):
        for t in range(n):
            rec = {}
            for k, (shape, dt) in FIELDS.items():
                if k.endswith("_mask"):
                    m = np.zeros(shape, dt)
                    m[: rng.integers(0, shape[0] + 1)] = 1
                    rec[k] = m
                elif shape:
                    rec[k] = rng.normal(0, 0.5, shape).astype(dt)
                else:
                    rec[k] = float(rng.normal(0, 0.1)) if k == "reward" else 1.0
            rec["is_first"] = float(t % 50 == 0)
            rec["cont"] = 0.0 if t % 50 == 49 else 1.0
            rep.add(s, rec)
    return rep


def test_symlog_and_twohot_round_trip():
    x = torch.tensor([-300.0, -2.5, -0.01, 0.0, 0.3, 7.0, 1000.0])
    assert torch.allclose(symexp(symlog(x)), x, rtol=1e-5, atol=1e-5)
    th = TwoHot(63)
    enc = th.encode(x.clamp(-1e4, 1e4))
    assert torch.allclose(enc.sum(-1), torch.ones(len(x)))
    logits = torch.log(enc + 1e-12)
    assert torch.allclose(th.decode(logits), x, rtol=1e-3, atol=1e-3)


def test_set_encoder_is_permutation_invariant_and_handles_all_sizes():
    torch.manual_seed(0)
    enc = SetEncoder(9, 8, SORT_KEYS["obstacles"], 32, 16)
    x = torch.randn(5, 8, 9)
    for n in range(0, 9):
        mask = torch.zeros(5, 8)
        mask[:, :n] = 1
        perm = torch.randperm(8)
        a = enc(x, mask)
        b = enc(x[:, perm], mask[:, perm])
        assert a.shape == (5, 16)
        assert torch.allclose(a, b, atol=1e-5), n
    # padding content does not matter
    mask = torch.zeros(5, 8)
    mask[:, :3] = 1
    x2 = x.clone()
    x2[:, 3:] = 99.0
    assert torch.allclose(enc(x, mask), enc(x2, mask), atol=1e-5)


def test_set_decoder_targets_are_the_canonical_order():
    x = torch.tensor([[[1.0, 0.0] + [0.0] * 7, [0.2, 0.1] + [0.0] * 7, [0.5, 0.0] + [0.0] * 7]])
    mask = torch.tensor([[1.0, 1.0, 0.0]])
    xs, ms = canonical_order(x, mask, SORT_KEYS["obstacles"])
    assert ms.tolist() == [[1.0, 1.0, 0.0]] and xs[0, 0, 0] == pytest.approx(0.2)
    card = torch.zeros(1, 4)
    card[0, 2] = 10.0
    ce, se = SetDecoder.loss(card, xs.clone(), x, mask, SORT_KEYS["obstacles"])
    assert float(se) == pytest.approx(0.0) and float(ce) < 1e-3


def test_shapes_and_dtypes_through_the_whole_model():
    wm, ac = build(TINY, "cpu")
    batch = to_torch(fake_replay().sample(TINY.batch, TINY.seq), "cpu")
    loss, post, metrics = wm.loss(batch)
    assert loss.dtype == torch.float32 and loss.ndim == 0
    assert post["h"].shape == (4, 8, 32) and post["z"].shape == (4, 8, 16)
    rec = wm.reconstruct(torch.cat([post["h"], post["z"]], -1))
    assert rec["ego"].shape == (4, 8, len(om.EGO_FEATURES))
    assert rec["obstacles"].shape == (4, 8, om.MAX_OBSTACLES, len(om.OBSTACLE_FEATURES))
    assert rec["lanelets_mask"].shape == (4, 8, om.MAX_LANELETS)
    a_loss, c_loss, m = ac.losses(wm, post, batch["cont"])
    assert a_loss.ndim == 0 and c_loss.ndim == 0 and np.isfinite(m["imag_return"])
    feat = torch.cat([post["h"], post["z"]], -1)
    act = ac.actor.sample(feat)
    assert act.shape == (4, 8, 3) and act.abs().max() <= 1.0


def test_a_few_updates_lower_the_world_model_loss_on_a_fixed_batch():
    torch.manual_seed(1)
    wm, _ = build(TINY, "cpu")
    batch = to_torch(fake_replay().sample(TINY.batch, TINY.seq), "cpu")
    opt = torch.optim.Adam(wm.parameters(), 3e-3)
    first = float(wm.loss(batch)[0])
    for _ in range(30):
        opt.zero_grad()
        loss, _, _ = wm.loss(batch)
        loss.backward()
        opt.step()
    assert float(wm.loss(batch)[0]) < 0.8 * first


def test_checkpoint_save_load_gives_the_same_proposals(tmp_path):
    from l2s.world_model.inference import BatchProposer

    torch.manual_seed(2)
    wm, ac = build(TINY, "cpu")
    torch.save({"wm": wm.state_dict(), "ac": ac.state_dict(), "config": TINY.to_dict(),
                "counters": {}}, tmp_path / "model.pt")
    obs = {k: v[0, 0].numpy() for k, v in
           to_torch(fake_replay().sample(1, 1), "cpu").items() if k in FIELDS}
    p1, p2 = BatchProposer(str(tmp_path)), BatchProposer(str(tmp_path))
    g1 = p1.propose(["a"], [obs], [True])
    g2 = p2.propose(["a"], [obs], [True])
    assert np.allclose(g1, g2)
    assert g1.shape == (1, 3) and -5 <= g1[0, 0] <= 5 and 0.3 <= g1[0, 2] <= 1.5
    # batched proposals equal one-at-a-time proposals
    p3 = BatchProposer(str(tmp_path))
    gb = p3.propose(["a", "b"], [obs, obs], [True, True])
    assert np.allclose(gb[0], g1[0], atol=1e-5) and np.allclose(gb[1], g1[0], atol=1e-5)


def test_traced_step_equals_the_eager_model(tmp_path):
    """The frozen TorchScript step serves every batch size and set size like the eager one."""
    from l2s.world_model.inference import OBS_KEYS, BatchProposer

    torch.manual_seed(3)
    wm, ac = build(TINY, "cpu")
    torch.save({"wm": wm.state_dict(), "ac": ac.state_dict(), "config": TINY.to_dict(),
                "counters": {}}, tmp_path / "model.pt")
    seq = to_torch(fake_replay().sample(4, 3), "cpu")
    traced, eager = BatchProposer(str(tmp_path)), BatchProposer(str(tmp_path), compiled=False)
    traced.warm_up()                 # traces ahead of serving and leaves no run state behind
    assert len(traced._traced) == 1 and not traced.states and not traced.prev
    ids = ["a", "b", "c", "d"]
    for t in range(3):          # recurrent state carried over steps, masks varying per run
        obs = [{k: seq[k][b, t].numpy() for k in OBS_KEYS} for b in range(4)]
        for n in (1, 4):
            g1 = traced.propose(ids[:n], obs[:n], [t == 0] * n)
            g2 = eager.propose(ids[:n], obs[:n], [t == 0] * n)
            assert np.allclose(g1, g2, atol=1e-6)
    # empty, single and full sets in one batch (the masks select, the trace does not care)
    base = {k: seq[k][0, 0].numpy() for k in OBS_KEYS}
    batch = []
    for count in (0, 1, base["obstacles_mask"].shape[0]):
        o = dict(base)
        for key in ("obstacles_mask", "lanelets_mask"):
            o[key] = (np.arange(o[key].shape[0]) < count).astype(o[key].dtype)
        batch.append(o)
    ids = ["e", "f", "g"]
    assert np.allclose(traced.propose(ids, batch, [True] * 3),
                       eager.propose(ids, batch, [True] * 3), atol=1e-6)
    assert len(traced._traced) == 1          # one trace serves every batch size


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    from l2s.world_model.inference import CheckpointError, load_proposer

    with pytest.raises(CheckpointError, match="no model.pt"):
        load_proposer(str(tmp_path / "nothing"))


def test_device_selection():
    assert select_device("cpu").type == "cpu"
    auto = select_device(None)
    assert auto.type == ("cuda" if torch.cuda.is_available() else "cpu")
    if torch.cuda.is_available():
        dev = select_device("cuda")
        wm, ac = build(TINY, dev)
        assert next(wm.parameters()).is_cuda
        batch = to_torch(fake_replay().sample(TINY.batch, TINY.seq), dev)
        loss, post, _ = wm.loss(batch)
        a_loss, c_loss, _ = ac.losses(wm, post, batch["cont"])   # a full update on the GPU
        (loss + a_loss + c_loss).backward()
    else:
        with pytest.raises(ValueError, match="no CUDA device"):
            select_device("cuda")
    with pytest.raises(ValueError, match="cpu or cuda"):
        select_device("tpu")


def test_world_model_service_refuses_a_misshapen_observation_alone():
    """A wrongly shaped observation is dropped on arrival; it never reaches (and fails) the
    batch the other runs' observations share."""
    from l2s.net import wire
    from l2s.net.bus import run_keys
    from l2s.world_model.checkpoints import DEFAULT_CHECKPOINT
    from l2s.world_model.inference import OBS_KEYS
    from l2s.world_model.replay import FIELDS
    from services.world_model.service import WorldModelService

    class QuietBus:
        replica = "wm-test"

        def __getattr__(self, _name):
            return lambda *a, **k: None

    class LiveSim:
        alive = staticmethod(lambda _service: ["s0"])

    svc = WorldModelService(QuietBus(), DEFAULT_CHECKPOINT, "cpu", peers=LiveSim())
    good = {k: np.zeros(*FIELDS[k]) for k in OBS_KEYS}
    msg = lambda obs: {"run_id": "0f" * 16, "cycle": 0, "setting": "RL2", "planner": "p",  # noqa: E731
                       "simulator": "s0",
                       "is_first": True, "obs": obs}
    key = run_keys("0f" * 16, "s0")["observation"]
    with pytest.raises(wire.WireError, match="obstacles has shape"):
        svc.on_observation(key, msg({**good, "obstacles": np.zeros((3, 2))}))
    assert svc.queue.empty()
    svc.on_observation(key, msg(good))
    assert svc.queue.qsize() == 1


def test_world_model_service_answers_each_world_with_its_agent():
    """Without a named checkpoint the service loads each world's shipped agent and answers a
    CommonRoad run (its observation carries the scene's domain) with the real-traffic one,
    a generated run with the synthetic one, in the same batch; each goal names its agent, and
    a run keeps its agent."""
    from l2s.net import messages, wire
    from l2s.world_model.checkpoints import default_checkpoint
    from l2s.world_model.inference import OBS_KEYS, BatchProposer
    from l2s.world_model.replay import FIELDS
    from services.world_model.service import WorldModelService

    class RecordingBus:
        replica = "wm-test"

        def __init__(self):
            self.published = []

        def publish(self, key, payload):
            self.published.append(wire.decode(payload, "goal"))

        def __getattr__(self, _name):
            return lambda *a, **k: None

    class LiveSim:
        alive = staticmethod(lambda _service: ["s0"])

    bus = RecordingBus()
    svc = WorldModelService(bus, None, "cpu", peers=LiveSim())
    good = {k: np.zeros(*FIELDS[k]) for k in OBS_KEYS}
    base = {"cycle": 0, "setting": "RL2", "planner": "p", "simulator": "s0", "is_first": True,
            "obs": good, "_received": 0.0}
    synthetic = {**base, "run_id": "0a" * 16}
    real = {**base, "run_id": "0b" * 16, "fallback_domain": np.array([[-2, 0, 0.3], [2, 20, 1.5]])}
    svc._propose([synthetic, real])
    by_run = {m["run_id"]: messages.read_goal(m) for m in bus.published}
    ids = {w: BatchProposer(default_checkpoint(w), "cpu").checkpoint_id
           for w in ("synthetic", "commonroad")}
    assert ids["synthetic"] != ids["commonroad"]
    assert by_run[synthetic["run_id"]]["checkpoint"] == ids["synthetic"]
    assert by_run[synthetic["run_id"]].get("agent_domain") is None      # the paper's domain
    assert by_run[real["run_id"]]["checkpoint"] == ids["commonroad"]
    assert by_run[real["run_id"]]["agent_domain"] == "scene"
    assert svc.agents["commonroad"].proposer.states.keys() == {real["run_id"]}
    assert svc.agents["synthetic"].proposer.states.keys() == {synthetic["run_id"]}
    # a run keeps its first observation's agent (and state) to its end
    bus.published.clear()
    later = {k: v for k, v in real.items() if k != "fallback_domain"}
    svc._propose([{**later, "cycle": 1, "is_first": False}])
    assert bus.published[0]["checkpoint"] == ids["commonroad"]
    assert svc.agents["synthetic"].proposer.states.keys() == {synthetic["run_id"]}
    named = WorldModelService(RecordingBus(), default_checkpoint("synthetic"), "cpu",
                              peers=LiveSim())
    assert named.agents["commonroad"] is named.agents["synthetic"]
