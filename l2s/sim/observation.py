"""The structured observation O_t = [ego vector, obstacle set, lanelet set] (paper eq. 1).

Everything is in curvilinear coordinates around Gamma and scaled to roughly [-1, 1] by the
feature tables of `l2s.core.observation_spec` (docs/simulator.md repeats them), the spec that
also fixes the keys, shapes and dtypes the arrays here are allocated with. Sets have a variable
number of elements, padded to a fixed maximum with a mask; elements are ordered by distance to
the ego (nearest first), which matters only for padding, not for the permutation-invariant
encoders. The reward r_t travels beside the observation (env step return, wire message).
"""
from __future__ import annotations

import numpy as np

from l2s.core.observation_spec import (CLIP, EGO_FEATURES, FEATURE_DTYPE,  # noqa: F401
                                       LANELET_FEATURES, MAX_LANELETS, MAX_OBSTACLES,
                                       OBSERVATION, OBSTACLE_FEATURES)

SPEC = OBSERVATION              # the spec the builders below fill
OBS_WINDOW = (-30.0, 80.0)      # s range (relative to the ego) an obstacle must be in
LANE_WINDOW = (-20.0, 60.0)
LANE_PIECE = 25.0               # lanelets are cut into pieces of at most this length

EGO_SCALE = np.array([s for _, s in EGO_FEATURES])
OBSTACLE_SCALE = np.array([s for _, s in OBSTACLE_FEATURES])
LANELET_SCALE = np.array([s for _, s in LANELET_FEATURES])


def lanelet_pieces(path, lanes) -> np.ndarray:
    """Static lanelet features in Gamma's frame, (P, 7) raw units with absolute s."""
    rows = []
    for lane in lanes:
        s_c, d_c = path.to_curvilinear(lane.center[:, 0], lane.center[:, 1])
        width = np.hypot(*(lane.left - lane.right).T)
        inside = path.in_domain(s_c, d_c)
        if inside.sum() < 2:
            continue
        # direction of the lane relative to Gamma from the projected centreline
        ds = np.diff(s_c)
        direction = 1.0 if np.sum(ds[inside[1:] & inside[:-1]]) >= 0 else -1.0
        order = np.argsort(s_c) if direction > 0 else np.argsort(-s_c)
        s_c, d_c, width = s_c[order], d_c[order], width[order]
        lo, hi = float(min(s_c[0], s_c[-1])), float(max(s_c[0], s_c[-1]))
        for a in np.arange(lo, hi, LANE_PIECE):
            b = min(a + LANE_PIECE, hi)
            if b - a < 1.0:
                continue
            m = (s_c >= a - 1e-6) & (s_c <= b + 1e-6)
            if m.sum() < 2:
                continue
            da, db = np.interp([a, b], np.sort(s_c), d_c[np.argsort(s_c)])
            w = float(width[m].mean())
            on_route = float(np.all(np.abs(d_c[m]) <= 0.5 * w))
            rows.append((a, b, da, db, w, direction, on_route))
    return np.array(rows, dtype=float).reshape(-1, 7)


def ego_vector(ego_state, path, road, goal, t, time_limit, desired_speed,
               heading_rel) -> np.ndarray:
    s, s_dot, s_ddot, d, d_dot, d_ddot = ego_state
    k_here, k_ahead = path.lerp(path.kappa, *path.locate(np.array([s, s + 20.0])))
    left, right = road.at(path, np.array([s]))
    raw = np.array([s / max(goal.s_lo, 1.0), d, s_dot, d_dot, s_ddot, d_ddot, heading_rel,
                    k_here, k_ahead, left[0] - d, d - right[0], goal.s_lo - s,
                    time_limit - t, desired_speed])
    return np.clip(raw / EGO_SCALE, -CLIP, CLIP).astype(FEATURE_DTYPE)


def obstacle_set(ego_s, ego_s_dot, obs_sd, obs_sd_dot, obs_rel_heading, obs_sd_future,
                 dims, present) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle elements (max_obstacles, 9) and mask from precomputed per-step arrays."""
    ds = obs_sd[:, 0] - ego_s
    keep = present & (ds >= OBS_WINDOW[0]) & (ds <= OBS_WINDOW[1])
    idx = np.flatnonzero(keep)
    feats, mask = SPEC.zeros("obstacles"), SPEC.zeros("obstacles_mask")
    if idx.size:
        dist = np.hypot(ds[idx], obs_sd[idx, 1])
        idx = idx[np.argsort(dist, kind="stable")][:SPEC.max_obstacles]
        raw = np.column_stack([
            ds[idx], obs_sd[idx, 1], obs_sd_dot[idx, 0] - ego_s_dot, obs_sd_dot[idx, 1],
            obs_rel_heading[idx], dims[idx, 0], dims[idx, 1],
            obs_sd_future[idx, 0] - ego_s, obs_sd_future[idx, 1]])
        feats[:idx.size] = np.clip(raw / OBSTACLE_SCALE, -CLIP, CLIP)
        mask[:idx.size] = 1
    return feats, mask


def lanelet_set(ego_s, pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    feats, mask = SPEC.zeros("lanelets"), SPEC.zeros("lanelets_mask")
    if pieces.shape[0]:
        a = pieces[:, 0] - ego_s
        b = pieces[:, 1] - ego_s
        keep = np.flatnonzero((b >= LANE_WINDOW[0]) & (a <= LANE_WINDOW[1]))
        if keep.size:
            centre = np.abs(0.5 * (a[keep] + b[keep]))
            keep = keep[np.lexsort((np.abs(pieces[keep, 2]), centre))][:SPEC.max_lanelets]
            raw = pieces[keep].copy()
            raw[:, 0] -= ego_s
            raw[:, 1] -= ego_s
            feats[:keep.size] = np.clip(raw / LANELET_SCALE, -CLIP, CLIP)
            mask[:keep.size] = 1
    return feats, mask
