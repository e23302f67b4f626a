"""`l2s bench env`: in-process environment steps per second for a setting, on one core.

The environment is the training one (setting RL, uniform fallback with the -1 error
penalty) on a pool of pre-generated `train` scenarios (generation time reported on its own).
The policy is the shipped agent when a checkpoint exists (its inference is not timed: the
figure is the environment's cost under a trained policy), else a fixed nominal goal
(0 m, desired speed, 1.5 s) with noise, whose many infeasible proposals make the planner fall
back to B800 often. Reported: steps per second counting only `step` calls, counting `reset`
too, and the share of steps that needed the fallback.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from l2s.planner.buffers import set_planner_threads
from l2s.sim.env import L2SEnv
from l2s.sim.generator import generate_scenario
from l2s.core.results import write_json
from l2s.world_model.checkpoints import checkpoint_for


def run(setting: str = "RL", steps: int = 3000, seed: int = 0, pool: int = 200,
        checkpoint: str | None = None) -> dict:
    checkpoint = checkpoint_for("synthetic", checkpoint)
    threads = set_planner_threads(1)
    proposer = None
    if checkpoint and os.path.exists(os.path.join(checkpoint, "model.pt")):
        import torch

        from l2s.world_model.inference import load_proposer

        torch.set_num_threads(1)
        proposer = load_proposer(checkpoint, "cpu")
    t_pool = time.perf_counter()
    scenarios = [generate_scenario("train", seed, i).prepare() for i in range(pool)]
    pool_ms = (time.perf_counter() - t_pool) * 1e3 / pool
    env = L2SEnv(suite="train", seed=seed, setting=setting, scenarios=scenarios)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    step_times, reset_times, episodes, fallbacks, policy_s = [], [], 0, 0, 0.0
    for _ in range(50):        # warm-up: compile and touch every code path
        _, _, te, tr, _ = env.step(env.action_space.sample())
        if te or tr:
            obs, _ = env.reset()
    if proposer:
        proposer.reset()
    first, reward = True, 0.0
    t_all = time.perf_counter()
    for _ in range(steps):
        tp = time.perf_counter()
        if proposer:
            action = proposer(obs, reward, first)
        else:
            v = env.episode.scenario.desired_speed
            action = np.array([0.0, v, 1.5]) + rng.normal(0, [0.3, 0.5, 0.1])
        policy_s += time.perf_counter() - tp
        t0 = time.perf_counter()
        obs, reward, te, tr, info = env.step(np.clip(action, env.action_space.low,
                                                     env.action_space.high))
        step_times.append(time.perf_counter() - t0)
        fallbacks += info["stats"]["fallback"] != "none"
        first = False
        if te or tr:
            t1 = time.perf_counter()
            obs, _ = env.reset()
            reset_times.append(time.perf_counter() - t1)
            episodes += 1
            first, reward = True, 0.0
            if proposer:
                proposer.reset()
    wall = time.perf_counter() - t_all - policy_s
    st = np.array(step_times)
    return {"setting": setting, "steps": steps, "episodes": episodes, "planner_threads": threads,
            "policy": "agent " + proposer.checkpoint_id if proposer else "nominal+noise",
            "fallback_step_share": round(fallbacks / steps, 4),
            "steps_per_s": round(float(steps / st.sum()), 1),
            "steps_per_s_including_resets": round(steps / wall, 1),
            "step_ms": {"median": round(float(np.median(st)) * 1e3, 4),
                        "p95": round(float(np.percentile(st, 95)) * 1e3, 4)},
            "reset_ms": {"median": round(float(np.median(reset_times)) * 1e3, 3)
                         if reset_times else None},
            "scenario_generation_ms": round(pool_ms, 3), "pool": pool,
            "target_steps_per_s": 1000}


def main(json_path: str | None, setting: str, steps: int) -> dict:
    res = run(setting, steps)
    if json_path:
        write_json(json_path, res)
    print(json.dumps(res, indent=1), file=sys.stdout)
    return res
