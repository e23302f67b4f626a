"""The shipped agent: its goals are pinned (taken before the observation spec replaced the
simulator's feature tables in the model), and it is found from any working directory."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from l2s.world_model.checkpoints import DEFAULT_CHECKPOINT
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
    proposer = BatchProposer(DEFAULT_CHECKPOINT, "cpu", compiled=compiled)
    for cycle, observations in enumerate(synthetic_observations(7)):
        goals = proposer.propose(["a", "b", "c"], observations, [cycle == 0] * 3)
        assert goals == pytest.approx(np.array(PINNED_GOALS[cycle]), abs=1e-5)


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
