"""Compiled inner loops of :func:`lidarodom.image.make_image` (numba).

Kept apart so that the public module reads as the specification and this one
as the fast path.  The straightforward numpy version it must agree with is
:mod:`lidarodom.image._reference`.  Division of labour: numba does the
branchy per-point work (filtering, binning, minimum, interpolation) with
multiplies and compares only; numpy does the square roots and ``arctan2`` on
contiguous arrays, where its SIMD kernels are several times faster than
scalar calls in a loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_RAD2DEG = 180.0 / math.pi


@numba.njit(cache=True, nogil=True, inline="always")
def _above(z, rho2, tan_e):
    """True when the elevation of (rho, z) is >= atan(tan_e), without a square root."""
    if tan_e >= 0.0:
        return z >= 0.0 and z * z >= rho2 * tan_e * tan_e
    return z >= 0.0 or z * z <= rho2 * tan_e * tan_e


@numba.njit(cache=True, nogil=True, error_model="numpy")
def gather_candidates(points, r_min, tan_hi, tan_lo, xs, ys, zs, rho2s, r2s):
    """Compact the points that can land in a row into contiguous buffers; return their count.

    Kept: finite, not nearer than r_min, and inside the elevation band widened
    by a small margin (the exact row test comes later, from the angle itself).
    """
    n = 0
    r_min2 = r_min * r_min
    for i in range(points.shape[0]):
        x = np.float64(points[i, 0])
        y = np.float64(points[i, 1])
        z = np.float64(points[i, 2])
        rho2 = x * x + y * y
        r2 = rho2 + z * z
        if not (r2 >= r_min2) or r2 == math.inf:  # NaN fails the first test
            continue
        if _above(z, rho2, tan_hi) or not _above(z, rho2, tan_lo):  # the margin makes ">=" vs ">" moot
            continue
        xs[n] = x
        ys[n] = y
        zs[n] = z
        rho2s[n] = rho2
        r2s[n] = r2
        n += 1
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _bin_points(rs, elevation, azimuth, ranges, r_max, top_deg, row_deg, col_deg, starts, stops, offsets):
    n_rows = ranges.shape[0]
    inv_row = 1.0 / row_deg
    inv_col = 1.0 / col_deg
    for i in range(rs.shape[0]):
        e = np.float64(elevation[i]) * _RAD2DEG
        q = (top_deg - e) * inv_row  # 1/2 and 1/1 are exact, so this equals the division
        if not (0.0 <= q < n_rows):
            continue
        row = int(q)  # q >= 0, so truncation is the floor
        a = np.float64(azimuth[i]) * _RAD2DEG
        if a < 0.0:
            a += 360.0
        for s in range(starts.shape[0]):
            if starts[s] <= a < stops[s]:
                col = offsets[s] + int((a - starts[s]) * inv_col)
                col = min(col, offsets[s + 1] - 1)  # guard against rounding at the stop edge
                r = min(rs[i], r_max)
                if r < ranges[row, col]:
                    ranges[row, col] = r
                break


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill_row_segment(row, lo, hi, r_max):
    """Fill empty (inf) entries of row[lo:hi] in place, per SPEC step 5."""
    prev = -1
    for c in range(lo, hi):
        if math.isinf(row[c]):
            continue
        if prev < 0:
            for k in range(lo, c):  # before the first valid pixel: its value
                row[k] = row[c]
        else:
            gap = c - prev
            for k in range(prev + 1, c):  # between two valid pixels: linear in column index
                row[k] = row[prev] + (row[c] - row[prev]) * (k - prev) / gap
        prev = c
    if prev < 0:
        for k in range(lo, hi):  # a sector row without any return
            row[k] = r_max
    else:
        for k in range(prev + 1, hi):  # after the last valid pixel: its value
            row[k] = row[prev]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def bin_and_fill(rs, elevation, azimuth, ranges, r_max, top_deg, row_deg, col_deg, starts, stops, offsets):
    """Steps 2-5 of the data image into ``ranges`` (n_rows, n_cols), pre-filled with inf."""
    _bin_points(rs, elevation, azimuth, ranges, r_max, top_deg, row_deg, col_deg, starts, stops, offsets)
    for row in range(ranges.shape[0]):
        for s in range(starts.shape[0]):
            _fill_row_segment(ranges[row], offsets[s], offsets[s + 1], r_max)
