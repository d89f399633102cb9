"""Compiled inner loop of :func:`lidarodom.inference.quality.image_flow` (numba): column matching.

Per pixel of one sector of the scan at t, the mean absolute difference of log range over a
window of columns against the scan at t-1 shifted by -max_shift..max_shift columns; the
best shift with a parabola through its neighbours, and whether the match counts.  Only
pixels whose row has structure (the log range changes along it) are matched: on a VLP-16
town scan about one in six, which is what makes this cheap.
"""

from __future__ import annotations

import numba
import numpy as np

# flags of a pixel
STRUCTURED, MATCHED, AT_EDGE = 1, 2, 4


@numba.njit(cache=True, nogil=True, error_model="numpy")
def match_sector(t, p, max_shift, window, texture_min, distinct_ratio, shift, flags):
    """t, p (H, n) float32 -> shift (H, n) float64 [columns], flags (H, n) uint8 (in place)."""
    rows, n = t.shape
    half = window // 2
    n_shifts = 2 * max_shift + 1
    costs = np.empty(n_shifts)
    for h in range(rows):
        for w in range(half, n - half):
            texture = 0.0
            for j in range(w - half, w + half + 1):
                lo, hi = max(j - 1, 0), min(j + 1, n - 1)
                texture += abs(t[h, hi] - t[h, lo]) / (hi - lo)
            shift[h, w], flags[h, w] = 0.0, 0
            if texture < texture_min * window:
                continue
            flags[h, w] = STRUCTURED
            best, best_cost, n_finite = -1, np.inf, 0
            for k in range(n_shifts):
                s = k - max_shift
                if w - half - s < 0 or w + half - s >= n:
                    costs[k] = np.inf
                    continue
                c = 0.0
                for j in range(w - half, w + half + 1):
                    c += abs(t[h, j] - p[h, j - s])
                costs[k] = c
                n_finite += 1
                if c < best_cost:
                    best, best_cost = k, c
            if n_finite < 3:
                continue
            median = np.median(costs[np.isfinite(costs)])
            if (
                best == 0
                or best == n_shifts - 1
                or not np.isfinite(costs[best - 1])
                or not np.isfinite(costs[best + 1])
            ):
                flags[h, w] |= AT_EDGE  # the best shift is at the end of what could be searched here
                continue
            if not best_cost < distinct_ratio * median:
                continue
            lo, hi = costs[best - 1], costs[best + 1]
            curvature = lo + hi - 2.0 * best_cost
            offset = 0.5 * (lo - hi) / curvature if curvature > 0 else 0.0
            shift[h, w] = best - max_shift + min(max(offset, -0.5), 0.5)
            flags[h, w] |= MATCHED
