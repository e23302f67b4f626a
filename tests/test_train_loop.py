"""A short training run with a fixed seed gives the same numbers (pinned from the run before
`Trainer.run` was split into steps): the same RNG draws in the same order, the same updates,
the same log rows, across a resume."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numba
import pytest
import torch

from l2s.planner.buffers import set_planner_threads
from l2s.world_model import train
from l2s.world_model.config import WMConfig
from l2s.world_model.train_data import RealTraffic

SMALL = WMConfig(hidden=32, deter=32, stoch=4, classes=4, set_embed=16, batch=4, seq=8,
                 horizon=5, imag_starts=16, envs=2, scenario_pool=2, prefill=20,
                 train_ratio=2.0, replay_capacity=1000)
STEPS_PER_S = 260.0      # a clock counted in environment steps: a budget of 1 s is 260 steps

# (env_steps, updates, episodes, success_rate, return, episode_length, feasible_share,
#  wm_loss, actor_loss, critic_loss) of each log row
PINNED = [
    (260, 17, 2, 1.0, -36.3157, 121.5, 0.6874, 20.52773, 0.00496, 4.73368),
    (326, 21, 2, 0.0, 0.0, 0.0, 0.0, 21.79208, 0.00723, 4.99389),   # episode stats not resumed
]


def rows_of(path) -> list[tuple]:
    with open(path) as fh:
        return [(int(r["env_steps"]), int(r["updates"]), int(r["episodes"]),
                 *(float(r[k]) for k in ("success_rate", "return", "episode_length",
                                         "feasible_share", "wm_loss", "actor_loss",
                                         "critic_loss"))) for r in csv.DictReader(fh)]


@pytest.fixture
def step_clock(monkeypatch):
    """Wall-clock budgets and log/checkpoint periods replaced by a step count, so the run's
    length does not depend on the machine's speed."""
    monkeypatch.setattr(train.Trainer, "elapsed", lambda self: self.env_steps / STEPS_PER_S)
    monkeypatch.setattr(train, "LOG_EVERY_S", 1e9)
    monkeypatch.setattr(train, "CHECKPOINT_EVERY_S", 1e9)
    yield
    set_planner_threads(numba.config.NUMBA_NUM_THREADS)   # the trainer sets 1


def test_a_short_seeded_training_run_gives_the_pinned_numbers(tmp_path, step_clock):
    for budget_s, resume in ((1.0, False), (1.25, True)):
        trainer = train.Trainer(SMALL, str(tmp_path), seed=3, device="cpu",
                                minutes=(train.FINAL_SAVE_RESERVE_S + budget_s) / 60)
        trainer.run(resume=resume)
    rows = rows_of(tmp_path / "train_log.csv")
    assert len(rows) == len(PINNED)
    for row, pinned in zip(rows, PINNED):
        assert row[:3] == pinned[:3]
        assert row[3:] == pytest.approx(pinned[3:], rel=1e-3, abs=1e-4)
    for name in ("model.pt", "train_state.pt", "replay.npz", "config.json", "command.txt",
                 "curve.png"):
        assert (tmp_path / name).exists()


POOL = Path(__file__).resolve().parents[2] / "shared" / "scenarios" / "commonroad-pool"
REAL = ("DEU_Gar-1_1_T-1.xml", "ZAM_Merge-1_1_T-1.xml")     # single-map locations: train side


def test_real_traffic_drives_some_environments_and_a_resume_keeps_it(tmp_path, step_clock):
    """One of two environments drives the train side of a folder of real files; the run
    records which files and the agent's domain, and `main(resume=True)` goes on with both
    from config.json (its own default domain, "scene", does not replace the run's)."""
    pool = tmp_path / "pool"
    pool.mkdir()
    for name in REAL:
        (pool / name).write_bytes((POOL / name).read_bytes())
    out = tmp_path / "run"
    minutes = (train.FINAL_SAVE_RESERVE_S + 1.0) / 60
    train.Trainer(SMALL, str(out), seed=3, device="cpu", minutes=minutes,
                  real=RealTraffic(str(pool), 1), agent_domain="paper").run()
    with open(out / "config.json") as fh:
        saved = json.load(fh)
    record = saved["real_traffic"]
    assert record["files"] == list(REAL) and record["envs"] == 1 and not record["refused"]
    assert saved["env"]["agent_domain"] == "paper" and "inference" not in saved
    saved["inference"] = {"first_burn_in": 3}       # measured after training, then resumed
    with open(out / "config.json", "w") as fh:
        json.dump(saved, fh)
    train.main((train.FINAL_SAVE_RESERVE_S + 1.5) / 60, str(out), "cpu", 3, resume=True)
    with open(out / "config.json") as fh:
        saved = json.load(fh)
    assert saved["real_traffic"] == record and saved["env"]["agent_domain"] == "paper"
    assert saved["inference"] == {"first_burn_in": 3}      # the checkpoint writes keep it
    with open(out / "train_log.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and int(rows[0]["real_episodes"]) >= 1
    assert int(rows[0]["real_episodes"]) < int(rows[0]["episodes"])    # synthetic ones too
    train.Trainer(SMALL, str(out), seed=3, device="cpu", minutes=minutes,
                  real=RealTraffic(str(pool), 1), agent_domain="paper").run()
    with open(out / "config.json") as fh:
        assert "inference" not in json.load(fh)     # a new agent in the folder: not measured


def test_a_run_started_from_other_weights_keeps_them_until_its_first_update(tmp_path,
                                                                            step_clock):
    first = tmp_path / "first"
    train.Trainer(SMALL, str(first), seed=3, device="cpu",
                  minutes=(train.FINAL_SAVE_RESERVE_S + 0.5) / 60).run()
    assert train.init_config(str(first)) == SMALL
    no_update = SMALL.with_overrides({"prefill": 100000})      # collects, never updates
    second = tmp_path / "second"
    train.Trainer(no_update, str(second), seed=4, device="cpu", init=str(first),
                  minutes=(train.FINAL_SAVE_RESERVE_S + 0.5) / 60).run()
    a = torch.load(first / "model.pt", weights_only=False)
    b = torch.load(second / "model.pt", weights_only=False)
    assert b["counters"]["updates"] == 0 and b["counters"]["env_steps"] > 0
    for part in ("wm", "ac"):
        assert all(torch.equal(a[part][k], b[part][k]) for k in a[part])
    with open(second / "config.json") as fh:
        assert json.load(fh)["init"]["checkpoint"] == str(first)


@pytest.mark.parametrize("args, message", [
    (["--commonroad", "/no/such/dir"], "--commonroad: /no/such/dir is not a folder"),
    (["--real-envs", "2"], "--real-envs: needs --commonroad DIR"),
    (["--commonroad", str(POOL), "--real-envs", "16"], "--real-envs: must be in [1, 15]"),
    (["--init", "/no/such/dir"], "--init: no model.pt in /no/such/dir"),
    (["--agent-domain", "paper"], "--agent-domain: needs --commonroad DIR"),
    (["--commonroad", str(POOL), "--agent-domain", "lane"], "invalid choice: 'lane'"),
])
def test_bad_training_data_options_are_refused_naming_the_option(tmp_path, args, message):
    res = subprocess.run([sys.executable, "-m", "l2s.cli", "train", "--minutes", "1", "--out",
                          str(tmp_path / "out"), *args], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out" / "model.pt").exists()
