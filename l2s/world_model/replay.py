"""Replay of real episodes: one ring buffer per environment stream, sampled as windows.

Each record is one time step: the observation o_t, the action a_{t-1} that led to it (unit
space), the reward r_t received on arrival, cont_t (0 after a termination) and is_first_t.
Windows may cross episode boundaries; is_first resets the RSSM state inside the window.
"""
from __future__ import annotations

import numpy as np

from l2s.core.observation_spec import OBSERVATION, ObservationSpec

STEP_FIELDS = {          # stored beside the observation
    "action": ((3,), np.float32),
    "reward": ((), np.float32),
    "cont": ((), np.float32),
    "is_first": ((), np.float32),
}


def replay_fields(spec: ObservationSpec) -> dict[str, tuple[tuple[int, ...], type]]:
    """(shape, dtype) of everything a record holds: the spec's observation keys (masks too,
    as float32: the model reads floats) and the step fields."""
    return {**{k: (shape, np.float32) for k, shape in spec.shapes().items()}, **STEP_FIELDS}


FIELDS = replay_fields(OBSERVATION)


class Replay:
    def __init__(self, streams: int, capacity: int, seed: int = 0,
                 spec: ObservationSpec = OBSERVATION):
        self.streams = streams
        self.cap = max(capacity // streams, 64)
        self.fields = replay_fields(spec)
        self.data = {k: np.zeros((streams, self.cap, *shape), dtype)
                     for k, (shape, dtype) in self.fields.items()}
        self.pos = np.zeros(streams, np.int64)
        self.count = np.zeros(streams, np.int64)
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return int(self.count.sum())

    def add(self, stream: int, record: dict) -> None:
        p = self.pos[stream]
        for k in self.fields:
            self.data[k][stream, p] = record[k]
        self.pos[stream] = (p + 1) % self.cap
        self.count[stream] = min(self.count[stream] + 1, self.cap)

    def sample(self, batch: int, length: int) -> dict[str, np.ndarray]:
        ok = np.flatnonzero(self.count >= length)
        if ok.size == 0:
            raise ValueError("not enough data in replay for one window")
        streams = self.rng.choice(ok, batch)
        out = {k: np.empty((batch, length, *shape), dtype)
               for k, (shape, dtype) in self.fields.items()}
        for b, s in enumerate(streams):
            n = self.count[s]
            oldest = (self.pos[s] - n) % self.cap
            start = (oldest + self.rng.integers(0, n - length + 1)) % self.cap
            idx = (start + np.arange(length)) % self.cap
            for k in self.fields:
                out[k][b] = self.data[k][s, idx]
        out["is_first"][:, 0] = 1.0     # every window starts from the initial state
        return out

    def save(self, path: str) -> None:
        np.savez(path, pos=self.pos, count=self.count, **self.data)

    def load(self, path: str) -> None:
        with np.load(path) as z:
            if z["pos"].shape[0] != self.streams or z["ego"].shape[1] != self.cap:
                raise ValueError(f"{path}: replay shape does not match this configuration")
            self.pos, self.count = z["pos"], z["count"]
            for k in self.fields:
                self.data[k] = z[k]
