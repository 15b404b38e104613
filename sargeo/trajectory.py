"""Trajectory interpolation exactly as SPEC section 2.

Positions and velocities are each interpolated on their own by 8-point Lagrange polynomials
(window ``j-3 .. j+4`` for ``times[j] <= t < times[j+1]``, shifted inwards at the ends); the
acceleration is the derivative of the velocity interpolant. Outside the sampled span the
result is NaN (an error for the caller to flag, never an extrapolation).
"""

from __future__ import annotations

import weakref

import numpy as np

from . import kernels
from .scene import Trajectory

_TABLES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def trajectory_tables(traj: Trajectory) -> tuple:
    """The kernels' interpolation tables of ``traj`` (cached per trajectory object)."""
    tab = _TABLES.get(traj)
    if tab is None:
        tab = kernels.trajectory_tables(traj.times_s, traj.positions_m, traj.velocities_mps)
        _TABLES[traj] = tab
    return tab


def interpolate(traj: Trajectory, times) -> tuple:
    """Positions (N, 3) m, velocities (N, 3) m/s and accelerations (N, 3) m/s^2 at ``times``."""
    t = np.ascontiguousarray(np.atleast_1d(np.asarray(times, dtype=float)).ravel())
    out = kernels.trajectory_many(trajectory_tables(traj), t)
    return out[:, 0:3], out[:, 3:6], out[:, 6:9]
