"""Inference: load a checkpoint, keep the recurrent state per run, propose goals.

`BatchProposer` serves many concurrent runs with one forward pass (the world-model service
batches every live run's observation); `Proposer` is the single-run view that `l2s eval`
uses. Proposals are the actor's mode (deterministic evaluation) mapped to the goal domain.
"""
from __future__ import annotations

import hashlib
import os
import warnings

import numpy as np
import torch

from l2s.core.action import from_unit
from l2s.core.observation_spec import OBS_KEYS, OBSERVATION, ObservationSpec
from l2s.world_model.build import build
from l2s.world_model.checkpoints import (DEFAULT_CHECKPOINT,  # noqa: F401 - re-exported
                                         checked_burn_in, first_burn_in_of)
from l2s.world_model.config import WMConfig
from l2s.world_model.device import select_device
from l2s.world_model.rssm import RSSM

_WARM_UP = "\0warm-up"          # a run id no caller uses


class CheckpointError(ValueError):
    """A checkpoint directory that is missing or unreadable."""


def checkpoint_spec(blob: dict) -> ObservationSpec:
    """The observation spec a checkpoint was trained with (older ones record none: they were
    all trained on the simulator's observation)."""
    return ObservationSpec.from_dict(blob["observation"]) if "observation" in blob \
        else OBSERVATION


def load_checkpoint(path: str, device=None):
    file = os.path.join(path, "model.pt") if os.path.isdir(path) else path
    if not os.path.exists(file):
        raise CheckpointError(f"checkpoint: no model.pt at {path!r} (train one with "
                              "`l2s train --minutes M --out DIR`)")
    dev = select_device(device)
    try:
        blob = torch.load(file, map_location=dev, weights_only=False)
        cfg = WMConfig(**blob["config"])
        wm, ac = build(cfg, dev, checkpoint_spec(blob))
        wm.load_state_dict(blob["wm"])
        ac.load_state_dict(blob["ac"])
    except Exception as exc:    # noqa: BLE001 - whatever torch.load meets in a bad file
        raise CheckpointError(f"checkpoint {file!r} is unreadable "
                              f"({type(exc).__name__}: {exc})") from None
    wm.eval()
    ac.eval()
    with open(file, "rb") as fh:
        digest = hashlib.sha256(fh.read()).hexdigest()[:12]
    return wm, ac, cfg, dev, digest, blob.get("counters", {})


class _FilterStep(torch.nn.Module):
    """One inference step as a module of tensors only (what tracing needs): encode the
    observation, filter the posterior, take the actor's mode."""

    def __init__(self, wm, ac):
        super().__init__()
        self.wm, self.ac = wm, ac

    def forward(self, h, z, prev, first, ego, obstacles, obstacles_mask, lanelets, lanelets_mask):
        embed = self.wm.encode({"ego": ego, "obstacles": obstacles,
                                "obstacles_mask": obstacles_mask, "lanelets": lanelets,
                                "lanelets_mask": lanelets_mask})
        post = self.wm.rssm.filter_step({"h": h, "z": z}, prev, embed, first)
        return post["h"], post["z"], self.ac.actor.mode(RSSM.feat(post))


class BatchProposer:
    """Goals for many runs in one forward pass; per-run recurrent state lives here.

    The step is traced and frozen once per padded set shape (TorchScript): at batch 1 the
    eager model spends most of its time in Python dispatch of ~80 small ops, and the frozen
    graph cuts that to less than half (0.77 -> 0.3 ms on the development machine) with
    identical results; one trace serves every batch size. TorchScript is deprecated upstream
    but present in the pinned torch; `torch.export`'s module ran 2x slower than eager here and
    `torch.compile` needs a C++ toolchain at run time. Where tracing fails (a future torch),
    the eager module is used; `compiled=False` asks for it.
    """

    def __init__(self, path: str, device=None, compiled: bool = True,
                 first_burn_in: int | None = None):
        self.wm, self.ac, self.cfg, self.device, self.checkpoint_id, self.counters = \
            load_checkpoint(path, device)
        first_burn_in = (first_burn_in_of(path) if first_burn_in is None
                         else checked_burn_in(first_burn_in, "first_burn_in"))
        # A run's first observation is filtered this many more times before its first
        # proposal, as if the car had held that state for as many cycles (each pass with the
        # last proposal as the previous action). Why: at a run's first step the recurrent
        # state is the model's initial one, and the synthetic agent's first proposals
        # collapsed onto a few goals whatever the scene: 61 of the 99 synthetic test episodes
        # whose RL run needed the uniform fallback needed it at the first cycle, 49 only
        # there. Per agent, from its config.json (`checkpoints.first_burn_in_of`): 8 for the
        # synthetic one (chosen on the val suite), 0 for the one for real traffic
        # (docs/world_model.md, "The first observation, burned in").
        self.first_burn_in = first_burn_in
        self.spec = self.wm.spec          # what arriving observations must match
        self.step = _FilterStep(self.wm, self.ac).eval()
        self.compiled = compiled
        self._traced: dict[tuple, torch.jit.ScriptModule] = {}
        self.states: dict[str, dict[str, torch.Tensor]] = {}
        self.prev: dict[str, torch.Tensor] = {}

    def drop(self, run_id: str) -> None:
        self.states.pop(run_id, None)
        self.prev.pop(run_id, None)

    def warm_up(self) -> None:
        """Trace and optimise the step on an empty observation before serving: the first
        call traces (~0.2 s) and the second optimises (~15 ms), which a live run's first
        cycles would otherwise wait for."""
        obs = {k: self.spec.zeros(k) for k in OBS_KEYS}
        for first in (True, False, False):
            self.propose([_WARM_UP], [obs], [first])
        self.drop(_WARM_UP)

    def _run_step(self, args: tuple) -> tuple:
        if not self.compiled:
            return self.step(*args)
        key = tuple(tuple(a.shape[1:]) for a in args)
        fn = self._traced.get(key)
        if fn is None:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    fn = torch.jit.freeze(torch.jit.trace(self.step, args, check_trace=False))
            except Exception:          # noqa: BLE001 - any tracing failure: stay eager
                fn = self.step
            self._traced[key] = fn
        return fn(*args)

    @torch.inference_mode()
    def propose(self, run_ids: list[str], observations: list[dict], is_first: list[bool]
                ) -> np.ndarray:
        """Goals (n, 3) in the domain for n runs, one forward pass (and `first_burn_in` more
        for the runs that start here, on their first observation); updates each run's state."""
        actions = self._filter(run_ids, observations, is_first)
        starting = [i for i, f in enumerate(is_first) if f]
        if starting and self.first_burn_in:
            ids = [run_ids[i] for i in starting]
            obs = [observations[i] for i in starting]
            for _ in range(self.first_burn_in):
                burned = self._filter(ids, obs, [False] * len(ids))
            actions[starting] = burned
        return from_unit(actions)

    def _filter(self, run_ids: list[str], observations: list[dict], is_first: list[bool]
                ) -> np.ndarray:
        """One step of each run's filter: the actor's mode (n, 3) in the unit cube."""
        dev = self.device
        obs = [torch.as_tensor(np.stack([o[k] for o in observations]), dtype=torch.float32,
                               device=dev) for k in OBS_KEYS]
        init = self.wm.rssm.initial(1, dev)
        zero = torch.zeros(3, device=dev)
        h, z = (torch.cat([self.states.get(r, init)[k] if not f else init[k]
                           for r, f in zip(run_ids, is_first)], 0) for k in ("h", "z"))
        prev = torch.stack([zero if f else self.prev.get(r, zero)
                            for r, f in zip(run_ids, is_first)], 0)
        first = torch.as_tensor([float(f) for f in is_first], device=dev)
        h, z, action = self._run_step((h, z, prev, first, *obs))
        for i, r in enumerate(run_ids):
            self.states[r] = {"h": h[i:i + 1], "z": z[i:i + 1]}
            self.prev[r] = action[i]
        return action.cpu().numpy()


class Proposer:
    """One run at a time (what `l2s eval` needs): reset per episode, a goal per cycle."""

    RUN = "run"

    def __init__(self, path: str, device=None, first_burn_in: int | None = None):
        self.batch = BatchProposer(path, device, first_burn_in=first_burn_in)
        self.checkpoint_id = self.batch.checkpoint_id

    def reset(self) -> None:
        self.batch.drop(self.RUN)

    def __call__(self, observation: dict, reward: float, is_first: bool) -> np.ndarray:
        return self.batch.propose([self.RUN], [observation], [is_first])[0]


def load_proposer(path: str, device=None, first_burn_in: int | None = None) -> Proposer:
    return Proposer(path, device, first_burn_in)

