"""Where the footprint stands: the body's heading, not only the centre's course.

l2s plans the footprint centre as a point; its course is the direction it moves. For l2s's
own point model the body heads that way too. A vehicle whose no-slip point lies
`Vehicle.no_slip_offset` = b behind the centre (CommonRoad's kinematic single-track model:
the rear axle) turns its body less: on a path of curvature kappa its heading is the course
minus the slip angle asin(b kappa) (steady turn). The boundary check, the obstacle screen
and the exact verification must see that footprint, since it is the one the vehicle drives.
With b = 0 nothing here runs and nothing changes.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from l2s.core.vehicle import MAX_SLIP_SINE, Vehicle
from l2s.planner.buffers import COS, CREL, KAPPA, SIN, SREL, pick


def _rotate_to_body(buf, offset, max_sine):
    for i in prange(buf.shape[1]):
        for j in range(buf.shape[2]):
            sb = min(max(offset * buf[KAPPA, i, j], -max_sine), max_sine)
            cb = np.sqrt(1.0 - sb * sb)
            c, s = buf[COS, i, j], buf[SIN, i, j]
            buf[COS, i, j], buf[SIN, i, j] = c * cb + s * sb, s * cb - c * sb
            c, s = buf[CREL, i, j], buf[SREL, i, j]
            buf[CREL, i, j], buf[SREL, i, j] = c * cb + s * sb, s * cb - c * sb


_rotate_serial = njit(cache=True)(_rotate_to_body)
_rotate_parallel = njit(cache=True, parallel=True)(_rotate_to_body)


def body_footprint(buf: np.ndarray, vehicle: Vehicle) -> None:
    """Turn the candidates' heading fields (absolute and relative to Gamma) in place from
    the course to the body's heading."""
    if vehicle.no_slip_offset == 0.0:
        return
    fn = pick(_rotate_serial, _rotate_parallel, buf.shape[1])
    fn(buf, float(vehicle.no_slip_offset), MAX_SLIP_SINE)


def body_trajectory(traj: dict, vehicle: Vehicle) -> dict:
    """`traj` with `psi` the body's heading (the same dict when the centre does not slip)."""
    if vehicle.no_slip_offset == 0.0:
        return traj
    return {**traj, "psi": traj["psi"] - vehicle.body_slip(traj["kappa"])}
