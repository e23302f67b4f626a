"""Write the golden example messages (proto/examples/<type>.msgpack and the .json twin).

Run from the repository root: `python proto/generate_examples.py`. The messages are built by
the same functions the services use, from scenario test-0-0001 driven by B125 for 3 cycles,
with fixed run ids and timestamps so the files are reproducible.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from l2s.net import messages, wire  # noqa: E402
from l2s.planner.planner import Planner  # noqa: E402
from l2s.sim.episode import Episode, EpisodeConfig  # noqa: E402
from l2s.sim.generator import generate_scenario  # noqa: E402
from services.planner.service import candidate_message  # noqa: E402
from services.simulator.service import Run, observation_message, result_body, scene_message  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "examples")
RUN = "0123456789abcdef0123456789abcdef"
T0 = 1_800_000_000.0
TRAJ_KEYS = ("t", "s", "s_dot", "s_ddot", "d", "d_dot", "d_ddot", "x", "y", "psi", "v", "a",
             "kappa")


def fixed_stats(stats) -> dict:
    """Planner statistics with the run times replaced by a constant."""
    out = stats.to_dict()
    out["runtime_ms"] = {k: 0.1 for k in out["runtime_ms"]}
    return out


def main() -> None:
    os.makedirs(OUT, exist_ok=True)
    ep = Episode(generate_scenario("test", 0, 1), EpisodeConfig("B125"))
    run = Run(RUN, ep, "B125", planner="plan0", started_at=T0)
    planner = Planner()
    spec = messages.generated_scenario(suite="test", seed=0, index=1)
    msgs = {
        "start": messages.start(run_id=RUN, setting="B125", replan_steps=1, scenario=spec),
        "start_reply": messages.start_reply(run_id=RUN, accepted=True, busy=False, error=None),
        "scene": scene_message(run, "sim0"),
        "observation": observation_message(run, "sim0", sent_at=T0),
        "goal": messages.goal(run_id=RUN, cycle=0, planner="plan0", goal=np.array([0.5, 11.0, 1.5]),
                              checkpoint="000000000000", batch=1, inference_ms=0.5),
    }
    res = planner.plan(ep.problem(), "B125")
    msgs["plan"] = messages.plan(run_id=RUN, cycle=0, planner="plan0",
                                 trajectory={k: res.trajectory[k] for k in TRAJ_KEYS},
                                 stats=fixed_stats(res.stats))
    kept = planner.plan(ep.problem(), "B125", keep_candidates=True)
    msgs["candidates"] = candidate_message(RUN, 0, "plan0", "B125", kept)
    for _ in range(3):
        r = planner.plan(ep.problem(), "B125")
        ep.apply_plan(r.trajectory, fixed_stats(r.stats))
    ep.abort("example: stopped after 3 cycles")
    body = result_body(run, "sim0", finished_at=T0)
    body["summary"]["runtime_ms"] = [0.1] * len(body["summary"]["runtime_ms"])
    msgs["result"] = messages.result(**body)
    msgs["results"] = messages.results(simulator="sim0", results=[body])
    msgs["ack"] = messages.ack(run_ids=[RUN])
    msgs["ack_reply"] = messages.ack_reply(acked=1)
    for name, payload in msgs.items():
        with open(os.path.join(OUT, f"{name}.msgpack"), "wb") as fh:
            fh.write(payload)
        with open(os.path.join(OUT, f"{name}.json"), "w") as fh:
            json.dump(wire.to_jsonable(wire.decode(payload, name)), fh, indent=1)
            fh.write("\n")
    print(f"wrote {len(msgs)} examples to {OUT}")


if __name__ == "__main__":
    main()
