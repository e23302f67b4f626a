"""Where the footprint stands relative to the planned point.

l2s plans one point of the car as a point that does not slip. In its own model that point is
the footprint centre. In CommonRoad's kinematic single-track (KS) model the point that never
slips is the rear axle, `Vehicle.no_slip_offset` = b behind the centre: planning the rear
axle makes the point model exact for KS (the rear axle moves along the body's heading with
the curvature tan(delta) / wheelbase), and the footprint then stands b ahead of the planned
point along the heading. The boundary check puts the corners there itself (`checks`); here
the obstacle screen's and the exact verification's poses are moved to the footprint centre.
With b = 0 nothing here runs and nothing changes.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from l2s.core.vehicle import Vehicle
from l2s.planner import buffers
from l2s.planner.buffers import COS, SIN, X, Y, kernel_stamp, refresh_if_stale


def _shift(buf, offset):
    for i in range(buf.shape[1]):
        for j in range(buf.shape[2]):
            buf[X, i, j] += offset * buf[COS, i, j]
            buf[Y, i, j] += offset * buf[SIN, i, j]


_shift_serial = njit(cache=True)(_shift)     # a few flops per step: threads never pay


def to_footprint_centres(buf: np.ndarray, vehicle: Vehicle) -> None:
    """Move the candidates' x, y in place from the planned point to the footprint centre."""
    if vehicle.no_slip_offset == 0.0:
        return
    _shift_serial(buf, float(vehicle.no_slip_offset))


def trajectory_heading(traj: dict, heading=None) -> tuple[np.ndarray, np.ndarray]:
    """(cos psi, sin psi) of a trajectory: `heading` where the caller has it already (the
    planner works it out once for the footprint, the exact check and the clearance)."""
    if heading is not None:
        return heading
    psi = np.asarray(traj["psi"], float)
    return np.cos(psi), np.sin(psi)


def footprint_trajectory(traj: dict, vehicle: Vehicle, heading=None) -> dict:
    """`traj` with x, y at the footprint centre (the same dict when the offset is 0);
    `heading`: as `trajectory_heading` takes it."""
    b = vehicle.no_slip_offset
    if b == 0.0:
        return traj
    c, s = trajectory_heading(traj, heading)
    return {**traj, "x": traj["x"] + b * c, "y": traj["y"] + b * s}


# the module whose layout this module's kernels read
_STAMP = kernel_stamp(buffers)


@njit(cache=True)
def _layout():
    """`_STAMP` as this module's kernels were compiled with it (`buffers.refresh_if_stale`)."""
    return _STAMP


refresh_if_stale(globals(), _layout, _STAMP)
