"""The rays a data image can use: cast only those when nothing but the image is kept.

The data image (:mod:`lidarodom.image`) keeps the returns inside its elevation rows
and azimuth sectors, not nearer than ``r_min``.  A point lies on its ray, so its
sensor-frame azimuth is the ray's, and its elevation is the ray's but for the
laser's vertical offset: ``atan2(r sin(e) + dz, r cos(e))``, which tends to ``e``
with range and is furthest from it at the nearest range kept.  A ray is cast when
that interval of elevations, and its azimuth, reach into the image's field of view
widened by :data:`MARGIN_DEG`; no other ray can land in the image.

For the paper's 8 x 300 image and the VLP-16 that is 8 of the 16 lasers over 300 of
the 360 degrees: 42 % of the rays.  Every random draw of the sweep is still made for
every ray, so the rays cast return exactly what the full sweep returns, and the data
image of the scan is the same, bit for bit (``tests/sim/test_image_rays.py``).  Only
the scan's other points are missing: this is for streaming into the dataset store
(``lidarodom simulate --store``), never for recordings (KITTI ``.bin``, pcap) or
for baselines that register whole scans (those re-simulate all rays: ``open_sim``).
"""

from __future__ import annotations

import numba
import numpy as np

from lidarodom.image import ImageSpec

__all__ = ["MARGIN_DEG", "ImageRays"]

MARGIN_DEG = 0.05  # the field of view is widened by this much (the image's own prefilter: 0.01)
_NEAR_SLACK_M = 0.05  # range noise: a ray may return a little nearer than the r_min it is kept at


class ImageRays:
    """``cast_mask`` for :func:`lidarodom.sim.lidar.sweep`: the rays the data image of ``spec`` can use."""

    def __init__(self, spec: ImageSpec) -> None:
        self.spec = spec
        bottom = spec.elevation_top_deg - spec.n_rows * spec.row_height_deg
        self._band = (np.radians(bottom - MARGIN_DEG), np.radians(spec.elevation_top_deg + MARGIN_DEG))
        self._sectors = [(a - MARGIN_DEG, b + MARGIN_DEG) for a, b in spec.sectors_deg]

    def beams(self, elevation_rad: np.ndarray, vertical_offset_m: np.ndarray) -> np.ndarray:
        """Bool (n_beams,): the lasers whose points may fall into the image's rows."""
        e = np.asarray(elevation_rad, float)
        r = max(self.spec.r_min - _NEAR_SLACK_M, 0.05)
        near = np.arctan2(r * np.sin(e) + vertical_offset_m, r * np.cos(e))
        lo, hi = np.minimum(near, e), np.maximum(near, e)
        return (hi >= self._band[0]) & (lo <= self._band[1])

    def azimuths(self, azimuth_rad: np.ndarray) -> np.ndarray:
        """Bool, shaped like ``azimuth_rad`` (sensor frame): inside a (widened) sector."""
        a = np.ascontiguousarray(azimuth_rad, np.float64)
        return _in_sectors(a.ravel(), np.array(self._sectors, np.float64)).reshape(a.shape)

    def __call__(self, azimuth_rad: np.ndarray, elevation_rad: np.ndarray, vertical_offset_m: np.ndarray):
        """Bool (n_cols, n_beams): the rays to cast."""
        return self.azimuths(azimuth_rad) & self.beams(elevation_rad, vertical_offset_m)[None, :]


@numba.njit(cache=True)
def _in_sectors(azimuth_rad, sectors_deg):
    """Bool (N,): azimuth (any real, rad) inside a [start, stop) sector in degrees (may reach past 0 or 360)."""
    out = np.zeros(azimuth_rad.shape[0], np.bool_)
    for i in range(azimuth_rad.shape[0]):
        a = np.degrees(azimuth_rad[i]) % 360.0
        for k in range(sectors_deg.shape[0]):
            start, stop = sectors_deg[k, 0], sectors_deg[k, 1]
            if (start <= a < stop) or a + 360.0 < stop or a - 360.0 >= start:
                out[i] = True
                break
    return out
