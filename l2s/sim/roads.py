"""Road segments for generated scenarios: straight, arc and S-curve base lines with lanes.

The base line is the centre of lane 0 (the right lane); lane k's centre lies k lane widths
to its left. Positions on the road are (s, offset) in the base line's own Frenet frame, so
lane-following traffic and lane changes are curves of constant or smoothly varying offset.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from l2s.core.geometry import ReferencePath, arc_polyline, reference_path, straight_polyline
from l2s.sim.scenario import Lane


@dataclass(frozen=True)
class Road:
    kind: str                 # straight | arc | s_curve
    length: float
    lanes: int
    lane_width: float
    radius: float = 0.0       # arcs and S-curves
    left_turn: bool = True
    base: ReferencePath | None = None

    def lane_center_offset(self, lane: int) -> float:
        return lane * self.lane_width

    @property
    def d_right(self) -> float:
        return -0.5 * self.lane_width

    @property
    def d_left(self) -> float:
        return (self.lanes - 0.5) * self.lane_width


def base_polyline(kind: str, length: float, radius: float, left_turn: bool) -> np.ndarray:
    if kind == "straight":
        return straight_polyline(length, step=2.0)
    if kind == "arc":
        return arc_polyline(radius, length, step=1.0, left=left_turn)
    if kind == "s_curve":
        half = length / 2
        a = arc_polyline(radius, half, step=1.0, left=left_turn)
        b = arc_polyline(radius, half, step=1.0, left=not left_turn, origin=a[-1],
                         heading=(1 if left_turn else -1) * half / radius)
        return np.vstack([a, b[1:]])
    raise ValueError(f"unknown road kind {kind!r}")


def make_road(kind: str, length: float, lanes: int, lane_width: float, radius: float = 0.0,
              left_turn: bool = True) -> Road:
    base = reference_path(base_polyline(kind, length, radius, left_turn), smoothing_m=0.0)
    return Road(kind, length, lanes, lane_width, radius, left_turn, base)


def lanes_of(road: Road, spacing: float = 2.0) -> list[Lane]:
    s = np.arange(0.0, road.length + 1e-9, spacing)
    out = []
    for k in range(road.lanes):
        c = road.lane_center_offset(k)
        pts = [np.column_stack(road.base.to_cartesian(s, np.full_like(s, c + off)))
               for off in (0.0, 0.5 * road.lane_width, -0.5 * road.lane_width)]
        out.append(Lane(id=k + 1, center=pts[0], left=pts[1], right=pts[2],
                        left_neighbour=k + 2 if k + 1 < road.lanes else None,
                        right_neighbour=k if k > 0 else None))
    return out


def smoothstep(u):
    """Quintic 0 -> 1 with zero slope and curvature at both ends (lane-change profile)."""
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u * u)


def offset_profile(s, start: float, end: float, d_from: float, d_to: float):
    return d_from + (d_to - d_from) * smoothstep((np.asarray(s, float) - start) / max(end - start, 1e-9))
