"""What the training environments drive: the synthetic train suite, and optionally real
CommonRoad traffic from the train side of a folder's map-disjoint split (sim/pool_split.py).

Real files go to a fixed number of the batched environments (`real_envs` of `envs`), so the
share of real driving is set by the command, not by how long real episodes are. Only the train
side is ever loaded; the validation side stays unseen for `l2s eval --split validation`.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from l2s.sim.pool_split import split_files, xml_names
from l2s.sim.scenario import Scenario, ScenarioError


class TrainDataError(ValueError):
    """A training-data option that cannot work; `field` names the option."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field


@dataclass(frozen=True)
class RealTraffic:
    """The real-traffic part of a run: the folder and how many environments drive it."""
    directory: str
    envs: int

    def validate(self, total_envs: int) -> "RealTraffic":
        """Refuses what cannot work before the run spends time on it (the folder, the
        environment count, a train side with files)."""
        if not os.path.isdir(self.directory):
            raise TrainDataError("--commonroad", f"{self.directory} is not a folder")
        if not 1 <= self.envs < total_envs:
            raise TrainDataError("--real-envs", f"must be in [1, {total_envs - 1}] (the run "
                                 f"has {total_envs} environments and keeps synthetic ones), "
                                 f"got {self.envs}")
        self.train_files()
        return self

    def train_files(self) -> list[str]:
        try:
            train = split_files(xml_names(self.directory))["train"]
        except ValueError as exc:
            raise TrainDataError("--commonroad", str(exc)) from None
        if not train:
            raise TrainDataError("--commonroad", f"the split of {self.directory} leaves no "
                                 "file on the train side")
        return train

    def load(self) -> tuple[list[Scenario], dict]:
        """The train side's scenarios (files l2s refuses are left out and listed) and the
        record that goes into the checkpoint's config.json."""
        from l2s.sim.commonroad_io import load_commonroad

        t0 = time.time()
        scenarios, used, refused = [], [], {}
        for name in self.train_files():
            try:
                scenarios.append(load_commonroad(os.path.join(self.directory, name)))
                used.append(name)
            except ScenarioError as exc:
                refused[name] = str(exc)
        if not scenarios:
            raise TrainDataError("--commonroad", f"l2s refuses every train file of "
                                 f"{self.directory}")
        print(f"loaded {len(scenarios)} real train files ({len(refused)} refused) in "
              f"{time.time() - t0:.1f} s", file=sys.stderr, flush=True)
        return scenarios, {"directory": os.path.abspath(self.directory), "envs": self.envs,
                           "split": "train", "files": used, "refused": refused}
