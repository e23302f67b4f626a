"""The world model and its agent built together from a config and an observation spec
(what training, a checkpoint and the tests construct the same way)."""
from __future__ import annotations

from l2s.core.observation_spec import OBSERVATION, ObservationSpec
from l2s.world_model.agent import ActorCritic
from l2s.world_model.config import WMConfig
from l2s.world_model.model import WorldModel


def build(cfg: WMConfig, device, spec: ObservationSpec = OBSERVATION
          ) -> tuple[WorldModel, ActorCritic]:
    wm = WorldModel(cfg, spec).to(device)
    ac = ActorCritic(cfg, wm.rssm.feat_size).to(device)
    return wm, ac
