"""`l2s bench world-model`: inference latency and set-autoencoder quality of a checkpoint.

Latency: BatchProposer.propose for batch 1 and batch 64 (distinct runs, steady state),
median over repetitions, with 1 torch thread (the services' and the command line's default)
and with all cores; `busy` > 0 adds the 1-thread figures with N other processes spinning, in
blocks alternating with idle ones (l2s.tools.busy), and their ratio to idle. Reconstruction: held-out observations
(`val` suite, driven by B125) filtered through the world model; the decoders' cardinality
accuracy (argmax = true size) for both sets and the per-feature RMSE of present elements
(canonical order), plus the ego vector's per-feature RMSE. Units are the observation's
scaled units (docs/simulator.md).
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
import torch

from l2s.planner.planner import Planner
from l2s.sim import observation as om
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.generator import generate_scenario
from l2s.world_model.inference import OBS_KEYS, BatchProposer
from l2s.world_model.rssm import RSSM
from l2s.world_model.sets import SORT_KEYS, canonical_order
from l2s.core.results import write_json
from l2s.tools.busy import Busy, load_average, ratio


def held_out_sequences(n_scenarios: int, seed: int = 0, max_len: int = 120):
    """Observation sequences (dict of (T, ...) arrays) of B125 drives on `val` scenarios."""
    planner = Planner()
    out = []
    for i in range(n_scenarios):
        ep = Episode(generate_scenario("val", seed, i), EpisodeConfig("B125"), planner)
        seq, acts = [], []
        while not ep.done and len(seq) < max_len:
            seq.append(ep.observation())
            res = planner.plan(ep.problem(), "B125")
            acts.append(res.stats.chosen_goal)
            ep.apply(res)
        out.append(({k: np.stack([o[k] for o in seq]) for k in OBS_KEYS}, np.array(acts)))
    return out


@torch.inference_mode()
def reconstruction(proposer: BatchProposer, sequences) -> dict:
    from l2s.core.action import to_unit

    wm, dev = proposer.wm, proposer.device
    torch.manual_seed(0)        # observe() samples the posterior: the same figures every run
    card_hits = {k: [] for k in ("obstacles", "lanelets")}
    sq = {k: [] for k in ("obstacles", "lanelets")}
    ego_sq = []
    for obs, acts in sequences:
        t = obs["ego"].shape[0]
        batch = {k: torch.as_tensor(v, dtype=torch.float32, device=dev)[None] for k, v in obs.items()}
        prev = np.vstack([np.zeros((1, 3)), to_unit(acts[:-1])]) if t > 1 else np.zeros((1, 3))
        batch["action"] = torch.as_tensor(prev, dtype=torch.float32, device=dev)[None]
        batch["is_first"] = torch.zeros(1, t, device=dev)
        batch["is_first"][0, 0] = 1
        post, _ = wm.observe(batch)
        feat = RSSM.feat(post)
        rec = wm.reconstruct(feat)
        ego_sq.append(((rec["ego"] - batch["ego"]) ** 2)[0].cpu().numpy())
        for k in card_hits:
            xs, ms = canonical_order(batch[k], (batch[f"{k}_mask"] > 0.5).float(), SORT_KEYS[k])
            n_true = ms.sum(-1).long()
            n_pred = rec[f"{k}_card_logits"].argmax(-1)
            card_hits[k].append((n_true == n_pred)[0].cpu().numpy())
            err = ((rec[k] - xs) ** 2) * ms.unsqueeze(-1)
            sq[k].append((err[0].sum((0, 1)).cpu().numpy(), float(ms.sum())))
    feats = {"obstacles": om.OBSTACLE_FEATURES, "lanelets": om.LANELET_FEATURES}
    out = {"ego_rmse": {name: round(float(v), 4) for (name, _), v in
                        zip(om.EGO_FEATURES, np.sqrt(np.concatenate(ego_sq).mean(0)))}}
    for k in card_hits:
        total = sum(c for _, c in sq[k])
        rmse = np.sqrt(sum(s for s, _ in sq[k]) / max(total, 1.0))
        out[k] = {"cardinality_accuracy": round(float(np.concatenate(card_hits[k]).mean()), 4),
                  "elements": int(total),
                  "rmse": {name: round(float(v), 4) for (name, _), v in zip(feats[k], rmse)}}
    out["observations"] = int(sum(o["ego"].shape[0] for o, _ in sequences))
    return out


def latency(proposer: BatchProposer, obs: dict, reps: int = 300, busy: int = 0) -> dict:
    """Per batch size, with 1 torch thread (what the service uses) and with all cores."""
    import os

    out = {}
    for threads in sorted({1, os.cpu_count() or 1}):
        torch.set_num_threads(threads)
        out[f"threads_{threads}"] = _latency(proposer, obs, reps)
    torch.set_num_threads(1)
    if busy:
        out["threads_1_busy"] = _busy_latency(proposer, obs, reps, busy)
    out["targets"] = {"batch_1_median_ms": 1.5, "batch_64_over_batch_1_below": 8.0}
    return out


def _busy_latency(proposer: BatchProposer, obs: dict, reps: int, busy: int,
                  blocks: int = 10) -> dict:
    """Batch-1 and batch-64 latency idle and busy, from alternating blocks."""
    one = {k: obs[k][0] for k in OBS_KEYS}
    out = {"processes": busy, "load_average_before": load_average()}
    with Busy(busy) as spinners:
        for b in (1, 64):
            ids, items = [f"r{i}" for i in range(b)], [one] * b
            proposer.propose(ids, items, [True] * b)
            times = {False: [], True: []}
            per = max(3, (reps if b == 1 else max(reps // 4, 30)) // blocks)
            for _ in range(blocks):
                for on in (False, True):
                    spinners.resume() if on else spinners.pause()
                    for _ in range(per):
                        t0 = time.perf_counter()
                        proposer.propose(ids, items, [False] * b)
                        times[on].append((time.perf_counter() - t0) * 1e3)
            idle, loaded = float(np.median(times[False])), float(np.median(times[True]))
            out[f"batch_{b}_ms"] = {"idle_median": round(idle, 4),
                                    "busy_median": round(loaded, 4),
                                    "busy_p95": round(float(np.percentile(times[True], 95)), 4),
                                    "busy_over_idle": ratio(loaded, idle)}
    out["load_average_after"] = load_average()
    return out


def _latency(proposer: BatchProposer, obs: dict, reps: int) -> dict:
    one = {k: obs[k][0] for k in OBS_KEYS}
    res = {}
    for b in (1, 64):
        ids = [f"r{i}" for i in range(b)]
        items = [one] * b
        proposer.propose(ids, items, [True] * b)
        for _ in range(20):
            proposer.propose(ids, items, [False] * b)
        ts = []
        for _ in range(reps if b == 1 else max(reps // 4, 30)):
            t0 = time.perf_counter()
            proposer.propose(ids, items, [False] * b)
            ts.append((time.perf_counter() - t0) * 1e3)
        res[f"batch_{b}_ms"] = {"median": round(float(np.median(ts)), 4),
                                "p95": round(float(np.percentile(ts, 95)), 4)}
    res["batch_64_over_batch_1"] = round(res["batch_64_ms"]["median"] / res["batch_1_ms"]["median"], 2)
    return res


def main(json_path: str | None, checkpoint: str, n: int, device: str | None,
         busy: int = 0) -> dict:
    proposer = BatchProposer(checkpoint, device)
    print(f"collecting held-out observations from {n} val scenarios", file=sys.stderr)
    seqs = held_out_sequences(n)
    out = {"checkpoint": proposer.checkpoint_id, "device": str(proposer.device),
           "latency": latency(proposer, seqs[0][0], busy=busy), "reconstruction": reconstruction(proposer, seqs),
           "parameters": int(sum(p.numel() for p in proposer.wm.parameters())
                             + sum(p.numel() for p in proposer.ac.parameters()))}
    if json_path:
        write_json(json_path, out)
    print(json.dumps(out, indent=1))
    return out

