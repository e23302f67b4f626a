"""The shipped agent: its goals are pinned (taken before the observation spec replaced the
simulator's feature tables in the model), and it is found from any working directory."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from l2s.world_model.checkpoints import DEFAULT_CHECKPOINT, first_burn_in_of
from l2s.world_model.inference import BatchProposer

REPO = Path(__file__).resolve().parents[1]

# goals (d, s_dot, tau) for three runs over five cycles of `synthetic_observations(7)`
PINNED_GOALS = [
    [(4.184460, 14.658339, 1.493653), (0.183482, 14.836838, 1.493334),
     (4.006403, 14.813468, 1.408521)],
    [(0.805777, 13.262611, 1.499578), (-0.086237, 13.949399, 1.499119),
     (-1.613377, 14.439780, 1.499605)],
    [(-0.986613, 7.194963, 0.744746), (-0.744866, 8.869258, 1.433365),
     (-0.692265, 11.500904, 1.498043)],
    [(-1.185947, 6.550191, 1.475982), (-0.406573, 5.850668, 1.462126),
     (-0.526121, 12.307076, 1.487820)],
    [(-0.403810, 7.246017, 1.033595), (-0.577536, 7.381625, 1.179613),
     (-0.373436, 10.989206, 1.490486)],
]


def synthetic_observations(seed: int, runs: int = 3, cycles: int = 5) -> list[list[dict]]:
    """Observations of the simulator's shapes and dtypes, drawn from a fixed generator."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(cycles):
        step = []
        for _ in range(runs):
            obs = {"ego": np.clip(rng.normal(0, 0.5, 14), -10, 10).astype(np.float32)}
            for key, n, features in (("obstacles", 8, 9), ("lanelets", 8, 7)):
                obs[key] = rng.normal(0, 0.5, (n, features)).astype(np.float32)
                mask = np.zeros(n, np.int8)
                mask[: rng.integers(0, n + 1)] = 1
                obs[f"{key}_mask"] = mask
            step.append(obs)
        out.append(step)
    return out


@pytest.mark.parametrize("compiled", [True, False])
def test_the_shipped_checkpoint_gives_the_pinned_goals(compiled):
    # the model's own steps, as pinned: no burn-in of the first observation
    proposer = BatchProposer(DEFAULT_CHECKPOINT, "cpu", compiled=compiled, first_burn_in=0)
    for cycle, observations in enumerate(synthetic_observations(7)):
        goals = proposer.propose(["a", "b", "c"], observations, [cycle == 0] * 3)
        assert goals == pytest.approx(np.array(PINNED_GOALS[cycle]), abs=1e-5)


def test_a_runs_first_observation_is_burned_in_before_its_first_goal():
    """With burn-in K a starting run's first goal is what K more filter steps on its first
    observation give (each after the last goal), its later goals follow on from there, and
    a run already under way in the same batch advances one step only."""
    (o0, _, _), (o1, _, _) = synthetic_observations(7)[:2]
    k = first_burn_in_of(DEFAULT_CHECKPOINT)
    assert k == 8                          # chosen for this agent, in its config.json
    plain = BatchProposer(DEFAULT_CHECKPOINT, "cpu", first_burn_in=0)
    first_plain = g = plain.propose(["a"], [o0], [True])
    for _ in range(k):
        g = plain.propose(["a"], [o0], [False])
    later = plain.propose(["a"], [o1], [False])
    burned = BatchProposer(DEFAULT_CHECKPOINT, "cpu")
    first = burned.propose(["a"], [o0], [True])
    assert first == pytest.approx(g, abs=1e-6)
    assert not np.allclose(first, first_plain, atol=1e-3)     # the burn-in changes it here
    assert burned.propose(["a"], [o1], [False]) == pytest.approx(later, abs=1e-6)
    mixed = BatchProposer(DEFAULT_CHECKPOINT, "cpu")
    mixed.propose(["x"], [o0], [True])
    both = mixed.propose(["x", "y"], [o1, o0], [False, True])
    assert both[0] == pytest.approx(later[0], abs=1e-6)       # under way: one step
    assert both[1] == pytest.approx(first[0], abs=1e-6)       # starting: burned in
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="first_burn_in"):
            BatchProposer(DEFAULT_CHECKPOINT, "cpu", first_burn_in=bad)


def test_the_burn_in_is_read_per_agent_from_its_config(tmp_path):
    assert first_burn_in_of(str(REPO / "checkpoints" / "real")) == 0    # measured: no gain
    assert first_burn_in_of(str(tmp_path)) == 0                          # no config.json
    (tmp_path / "config.json").write_text(json.dumps({"seed": 0}))
    assert first_burn_in_of(str(tmp_path / "model.pt")) == 0             # no entry
    (tmp_path / "config.json").write_text(json.dumps({"inference": {"first_burn_in": 2}}))
    assert first_burn_in_of(str(tmp_path)) == 2
    (tmp_path / "config.json").write_text(json.dumps({"inference": {"first_burn_in": -1}}))
    with pytest.raises(ValueError, match="inference.first_burn_in"):
        first_burn_in_of(str(tmp_path))


def test_the_default_checkpoint_is_found_from_the_package():
    assert os.path.isabs(DEFAULT_CHECKPOINT)
    assert Path(DEFAULT_CHECKPOINT) == REPO / "checkpoints" / "default"
    assert (Path(DEFAULT_CHECKPOINT) / "model.pt").is_file()


def test_an_rl_setting_runs_from_any_working_directory(tmp_path):
    """`l2s render --setting RL2` outside the repository finds the shipped agent."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("L2S_CHECKPOINT", None)
    proc = subprocess.run([sys.executable, "-m", "l2s.cli", "render", "--setting", "RL2",
                           "--scenario", "test:0:1", "--out", "run.png", "--device", "cpu"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads(proc.stdout.splitlines()[0])
    assert summary["setting"] == "RL2"


def test_each_world_has_its_shipped_agent(monkeypatch, tmp_path):
    """checkpoints/default answers generated scenarios, checkpoints/real CommonRoad files
    (l2s/world_model/checkpoints.py); a folder without the second serves the first to both."""
    from l2s.world_model.checkpoints import agent_domain_of, checkpoint_for, default_checkpoint

    monkeypatch.delenv("L2S_CHECKPOINTS", raising=False)
    assert Path(default_checkpoint("synthetic")) == REPO / "checkpoints" / "default"
    assert Path(default_checkpoint("commonroad")) == REPO / "checkpoints" / "real"
    assert agent_domain_of(default_checkpoint("synthetic")) == "paper"
    assert agent_domain_of(default_checkpoint("commonroad")) == "scene"
    assert checkpoint_for("commonroad", "/my/agent") == "/my/agent"
    (tmp_path / "default").mkdir()
    (tmp_path / "default" / "model.pt").write_bytes(b"")
    monkeypatch.setenv("L2S_CHECKPOINTS", str(tmp_path))
    assert default_checkpoint("commonroad") == str(tmp_path / "default")
    with pytest.raises(ValueError, match="world must be one of"):
        default_checkpoint("mars")


def test_the_command_line_picks_the_agent_of_the_scenarios_world(monkeypatch):
    """`l2s eval` / `l2s render` without --checkpoint: a CommonRoad file or folder (driven by
    the KS model) gets the real-traffic agent, a generated scenario or suite the synthetic
    one; a named one wins."""
    from argparse import Namespace

    from l2s.cli import resolve_checkpoint

    monkeypatch.delenv("L2S_CHECKPOINTS", raising=False)
    folder = REPO.parent / "shared" / "scenarios" / "commonroad"
    xml = sorted(folder.glob("*.xml"))[0]
    for scenario, agent in ((str(xml), "real"), (str(folder), "real"), ("test:0:1", "default"),
                            (None, "default")):
        assert Path(resolve_checkpoint(Namespace(scenario=scenario, checkpoint=None))).name == agent
    assert resolve_checkpoint(Namespace(scenario=str(xml), checkpoint="/my/agent")) == "/my/agent"
    # a CommonRoad file not driven by its KS model plans in the paper's domain
    for tracking, agent in (("ks", "real"), ("auto", "real"), ("perfect", "default"),
                            ("single_track", "default")):
        args = Namespace(scenario=str(xml), checkpoint=None, tracking=tracking)
        assert Path(resolve_checkpoint(args)).name == agent
