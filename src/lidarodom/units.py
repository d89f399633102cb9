"""Report units: the library works in SI; km/h and deg/s appear only in reports, plots and the CLI."""

from __future__ import annotations

import math

__all__ = ["MPS_TO_KMH", "RADS_TO_DEGS", "SI_TO_REPORT", "to_kmh", "to_degs"]

MPS_TO_KMH = 3.6
RADS_TO_DEGS = 180.0 / math.pi
#: (speed, yaw rate) in SI -> (km/h, deg/s), for arrays (..., 2)
SI_TO_REPORT = (MPS_TO_KMH, RADS_TO_DEGS)


def to_kmh(speed_mps):
    """m/s -> km/h (scalars or arrays)."""
    return speed_mps * MPS_TO_KMH


def to_degs(yaw_rate_rads):
    """rad/s -> deg/s (scalars or arrays)."""
    return yaw_rate_rads * RADS_TO_DEGS
