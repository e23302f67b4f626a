"""The observation's contract: its keys, shapes and dtypes, defined once.

The simulator builds observations to this spec (`l2s.sim.observation`), the world model sizes
its encoders and decoders from the spec it is given, its replay stores the spec's arrays and
its service checks arriving observations against it; none of them imports another for it.
The feature tables (name, scale: feature = raw / scale) are the simulator's definition of
each feature; here they fix the feature counts. A checkpoint records the spec it was trained
with (`ObservationSpec.to_dict`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

EGO_FEATURES = (  # (name, scale): feature = raw / scale
    ("progress", 1.0),          # s / s_goal_lo
    ("d", 5.0),                 # lateral offset from Gamma [m]
    ("s_dot", 15.0),            # [m/s]
    ("d_dot", 5.0),             # [m/s]
    ("s_ddot", 10.0),           # [m/s^2]
    ("d_ddot", 10.0),           # [m/s^2]
    ("heading_rel", 0.5),       # psi - theta_Gamma [rad]
    ("kappa_here", 0.05),       # curvature of Gamma at s [1/m]
    ("kappa_ahead", 0.05),      # curvature of Gamma at s + 20 m [1/m]
    ("room_left", 5.0),         # d_left(s) - d [m]
    ("room_right", 5.0),        # d - d_right(s) [m]
    ("to_goal", 100.0),         # s_goal_lo - s [m]
    ("time_left", 30.0),        # time limit - t [s]
    ("desired_speed", 15.0),    # [m/s]
)
OBSTACLE_FEATURES = (
    ("ds", 50.0),               # s_obs - s_ego [m]
    ("d", 5.0),                 # lateral offset of the obstacle centre [m]
    ("ds_dot", 15.0),           # s_dot_obs - s_dot_ego [m/s]
    ("d_dot", 5.0),             # [m/s]
    ("heading_rel", 0.5),       # obstacle heading - theta_Gamma [rad]
    ("length", 5.0),            # [m]
    ("width", 2.0),             # [m]
    ("ds_1s5", 50.0),           # predicted s_obs(t + 1.5 s) - s_ego [m]
    ("d_1s5", 5.0),             # predicted d_obs(t + 1.5 s) [m]
)
LANELET_FEATURES = (
    ("ds_start", 50.0),         # lanelet piece start - s_ego along Gamma [m]
    ("ds_end", 50.0),           # lanelet piece end - s_ego [m]
    ("d_start", 5.0),           # centre offset at the start [m]
    ("d_end", 5.0),             # centre offset at the end [m]
    ("width", 5.0),             # mean width [m]
    ("direction", 1.0),         # +1 same direction as Gamma, -1 opposite
    ("on_route", 1.0),          # 1 if Gamma runs inside this lanelet piece
)
MAX_OBSTACLES = 8
MAX_LANELETS = 8
CLIP = 10.0                     # every feature lies in [-CLIP, CLIP]

OBS_KEYS = ("ego", "obstacles", "obstacles_mask", "lanelets", "lanelets_mask")
SET_KEYS = ("obstacles", "lanelets")     # padded sets, each with a `<key>_mask`
FEATURE_DTYPE = np.dtype(np.float32)
MASK_DTYPE = np.dtype(np.int8)           # what the simulator sends; the model reads floats


class ObservationError(ValueError):
    """An observation that does not fit the spec (a missing key, a wrong shape)."""


@dataclass(frozen=True)
class ObservationSpec:
    """Sizes of one observation: the ego vector and two padded sets with masks."""

    ego_features: int = len(EGO_FEATURES)
    obstacle_features: int = len(OBSTACLE_FEATURES)
    max_obstacles: int = MAX_OBSTACLES
    lanelet_features: int = len(LANELET_FEATURES)
    max_lanelets: int = MAX_LANELETS

    def sets(self) -> dict[str, tuple[int, int]]:
        """(features per element, maximum elements) of each set, in OBS_KEYS order."""
        return {"obstacles": (self.obstacle_features, self.max_obstacles),
                "lanelets": (self.lanelet_features, self.max_lanelets)}

    def fields(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """(shape, dtype) of every key, in OBS_KEYS order."""
        out = {"ego": ((self.ego_features,), FEATURE_DTYPE)}
        for key, (features, max_n) in self.sets().items():
            out[key] = ((max_n, features), FEATURE_DTYPE)
            out[f"{key}_mask"] = ((max_n,), MASK_DTYPE)
        return {k: out[k] for k in OBS_KEYS}

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {k: shape for k, (shape, _) in self.fields().items()}

    def zeros(self, key: str) -> np.ndarray:
        """An empty array for one key (an empty set: every mask entry 0)."""
        shape, dtype = self.fields()[key]
        return np.zeros(shape, dtype)

    def check(self, obs: dict, where: str = "obs") -> None:
        """Raise ObservationError unless `obs` has every key with its shape. Dtypes are not
        checked: a sender may use any numeric type, the model reads float32."""
        if not isinstance(obs, dict):
            raise ObservationError(f"{where} is not a map of arrays")
        for key, shape in self.shapes().items():
            if key not in obs:
                raise ObservationError(f"{where} lacks {key}")
            got = np.shape(obs[key])
            if got != shape:
                raise ObservationError(f"{where}.{key} has shape {got}, expected {shape}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "ObservationSpec":
        return cls(**{k: int(v) for k, v in data.items()})


OBSERVATION = ObservationSpec()       # the simulator's observation
