"""`l2s bench env`: in-process environment steps per second for a setting, on one core.

The policy is a fixed nominal goal (0 m, the scenario's desired speed, 1.5 s) with Gaussian
noise, so episodes end by collisions and goals as they would early in training. As in
training, the env draws from a pool of pre-generated `train` scenarios (generation time is
reported on its own). Reported: steps per second counting only `step` calls, and counting
`reset` (episode set-up on a pooled scenario) too.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from services.planner.buffers import set_planner_threads
from services.simulator.env import L2SEnv
from services.simulator.generator import generate_scenario
from l2s.results import write_json


def run(setting: str = "RL", steps: int = 3000, seed: int = 0, pool: int = 200) -> dict:
    threads = set_planner_threads(1)
    t_pool = time.perf_counter()
    scenarios = [generate_scenario("train", seed, i).prepare() for i in range(pool)]
    pool_ms = (time.perf_counter() - t_pool) * 1e3 / pool
    env = L2SEnv(suite="train", seed=seed, setting=setting, scenarios=scenarios)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    step_times, reset_times, episodes = [], [], 0
    for _ in range(50):        # warm-up: compile and touch every code path
        _, _, te, tr, _ = env.step(env.action_space.sample())
        if te or tr:
            env.reset()
    t_all = time.perf_counter()
    for _ in range(steps):
        v = env.episode.scenario.desired_speed
        action = np.array([0.0, v, 1.5]) + rng.normal(0, [0.3, 0.5, 0.1])
        t0 = time.perf_counter()
        _, _, te, tr, _ = env.step(np.clip(action, env.action_space.low, env.action_space.high))
        step_times.append(time.perf_counter() - t0)
        if te or tr:
            t1 = time.perf_counter()
            env.reset()
            reset_times.append(time.perf_counter() - t1)
            episodes += 1
    wall = time.perf_counter() - t_all
    st = np.array(step_times)
    return {"setting": setting, "steps": steps, "episodes": episodes, "planner_threads": threads,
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
