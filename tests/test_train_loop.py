"""A short training run with a fixed seed gives the same numbers (pinned from the run before
`Trainer.run` was split into steps): the same RNG draws in the same order, the same updates,
the same log rows, across a resume."""
import csv

import numba
import pytest

from l2s.planner.buffers import set_planner_threads
from l2s.world_model import train
from l2s.world_model.config import WMConfig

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
