"""One definition of the observation: the simulator builds it, the environment declares it,
the replay stores it, the model sizes itself from it and the service checks arrivals with it."""
import numpy as np
import pytest
import torch

from l2s.core.observation_spec import (OBS_KEYS, OBSERVATION, ObservationError,
                                       ObservationSpec)
from l2s.sim.env import L2SEnv
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.generator import generate_scenario
from l2s.world_model.build import build
from l2s.world_model.config import WMConfig
from l2s.world_model.inference import BatchProposer
from l2s.world_model.replay import FIELDS, Replay

TINY = WMConfig(hidden=32, deter=32, stoch=4, classes=4, set_embed=16, batch=4, seq=8,
                horizon=5, imag_starts=16, envs=2)
OTHER = ObservationSpec(ego_features=5, obstacle_features=3, max_obstacles=4,
                        lanelet_features=4, max_lanelets=6)   # sort keys read features 0-2


def test_the_simulator_builds_observations_to_the_spec():
    obs = Episode(generate_scenario("test", 0, 1), EpisodeConfig("B125")).observation()
    assert tuple(obs) == OBS_KEYS
    for key, (shape, dtype) in OBSERVATION.fields().items():
        assert obs[key].shape == shape and obs[key].dtype == dtype, key
    env = L2SEnv(suite="test", seed=0, setting="RL")
    first, _ = env.reset(seed=0)
    assert set(env.observation_space.spaces) == set(OBS_KEYS)
    assert env.observation_space.contains(first)


def test_replay_fields_are_the_spec_as_floats_plus_the_step():
    assert tuple(FIELDS)[:len(OBS_KEYS)] == OBS_KEYS
    for key, shape in OBSERVATION.shapes().items():
        assert FIELDS[key] == (shape, np.float32)
    assert Replay(2, 200, spec=OTHER).data["obstacles"].shape[2:] == (4, 3)


def test_the_model_sizes_itself_from_the_spec_it_is_given():
    wm, ac = build(TINY, "cpu", OTHER)
    assert wm.ego_enc.body[0].in_features == 5 and wm.ego_dec.head.out_features == 5
    obs = {k: torch.as_tensor(OTHER.zeros(k), dtype=torch.float32).expand(2, 3, *shape)
           for k, shape in OTHER.shapes().items()}
    assert wm.encode(obs).shape == (2, 3, TINY.hidden + 2 * TINY.set_embed)
    rec = wm.reconstruct(torch.zeros(2, wm.rssm.feat_size))
    assert rec["ego"].shape == (2, 5) and rec["obstacles"].shape == (2, 4, 3)
    assert rec["lanelets"].shape == (2, 6, 4)
    with pytest.raises(RuntimeError):           # the simulator's observation does not fit it
        wm.encode({k: torch.zeros(2, 3, *s) for k, s in OBSERVATION.shapes().items()})


def test_a_checkpoint_records_its_spec_and_inference_uses_it(tmp_path):
    wm, ac = build(TINY, "cpu", OTHER)
    torch.save({"wm": wm.state_dict(), "ac": ac.state_dict(), "config": TINY.to_dict(),
                "observation": OTHER.to_dict(), "counters": {}}, tmp_path / "model.pt")
    proposer = BatchProposer(str(tmp_path), "cpu")
    assert proposer.spec == OTHER
    proposer.warm_up()                  # empty observations of the recorded shapes
    goals = proposer.propose(["a"], [{k: OTHER.zeros(k) for k in OBS_KEYS}], [True])
    assert goals.shape == (1, 3)


def test_check_names_the_missing_key_or_the_wrong_shape():
    good = {k: OBSERVATION.zeros(k) for k in OBS_KEYS}
    OBSERVATION.check(good)
    OBSERVATION.check({k: v.astype(float).tolist() for k, v in good.items()})   # any numbers
    with pytest.raises(ObservationError, match=r"^o lacks lanelets$"):
        OBSERVATION.check({k: v for k, v in good.items() if k != "lanelets"}, "o")
    with pytest.raises(ObservationError, match=r"o.ego has shape \(3,\), expected \(14,\)"):
        OBSERVATION.check({**good, "ego": np.zeros(3)}, "o")
    with pytest.raises(ObservationError, match="not a map"):
        OBSERVATION.check([1, 2], "o")
    assert ObservationSpec.from_dict(OTHER.to_dict()) == OTHER


def test_the_world_model_service_checks_arrivals_against_the_models_spec(tmp_path):
    from l2s.net import wire
    from l2s.net.bus import run_keys
    from services.world_model.service import WorldModelService

    class QuietBus:
        replica = "wm-test"

        def __getattr__(self, _name):
            return lambda *a, **k: None

    class LiveSim:
        alive = staticmethod(lambda _service: ["s0"])

    wm, ac = build(TINY, "cpu", OTHER)
    torch.save({"wm": wm.state_dict(), "ac": ac.state_dict(), "config": TINY.to_dict(),
                "observation": OTHER.to_dict(), "counters": {}}, tmp_path / "model.pt")
    svc = WorldModelService(QuietBus(), str(tmp_path), "cpu", peers=LiveSim())
    msg = lambda obs: {"run_id": "0f" * 16, "cycle": 0, "setting": "RL2", "planner": "p",  # noqa: E731
                       "simulator": "s0",
                       "is_first": True, "obs": obs}
    key = run_keys("0f" * 16, "s0")["observation"]
    with pytest.raises(wire.WireError, match=r"observation.obs.ego has shape \(14,\)"):
        svc.on_observation(key, msg({k: OBSERVATION.zeros(k) for k in OBS_KEYS}))
    with pytest.raises(wire.WireError, match="observation.obs.obstacles_mask is missing"):
        svc.on_observation(key, msg({k: OTHER.zeros(k) for k in ("ego", "obstacles")}))
    assert svc.queue.empty()
    svc.on_observation(key, msg({k: OTHER.zeros(k) for k in OBS_KEYS}))
    assert svc.queue.qsize() == 1
