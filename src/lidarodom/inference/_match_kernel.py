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


@numba.njit(cache=True, nogil=True, inline="always")
def _select(buf, n, k):
    """The k-th smallest of buf[:n] (reorders buf[:n]; Hoare's selection, no allocation)."""
    lo, hi = 0, n - 1
    while lo < hi:
        pivot = buf[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return buf[k]


@numba.njit(cache=True, nogil=True)
def finite_median(values, buf):
    """np.median of the finite entries of ``values``, through ``buf`` (at least as long; no allocation)."""
    n = 0
    for v in values:
        if np.isfinite(v):
            buf[n] = v
            n += 1
    if n == 0:
        return np.nan
    upper = _select(buf, n, n // 2)
    if n % 2:
        return upper
    lower = buf[0]
    for i in range(n // 2):  # after the selection, buf[:n // 2] holds the smaller half
        lower = max(lower, buf[i])
    return 0.5 * (lower + upper)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def match_sector(t, p, max_shift, window, texture_min, distinct_ratio, shift, flags):
    """t, p (H, n) float32 -> shift (H, n) float64 [columns], flags (H, n) uint8 (in place)."""
    rows, n = t.shape
    half = window // 2
    n_shifts = 2 * max_shift + 1
    costs = np.empty(n_shifts)
    scratch = np.empty(n_shifts)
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
            median = finite_median(costs, scratch)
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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve(y, lever, keep):
    """Least squares of y = a * lever - b over ``keep``: (a, b, RMS residual, var factor of a, of b)."""
    n = s_l = s_ll = s_y = s_ly = 0.0
    for i in range(y.shape[0]):
        if keep[i]:
            n += 1.0
            s_l += lever[i]
            s_ll += lever[i] * lever[i]
            s_y += y[i]
            s_ly += lever[i] * y[i]
    det = n * s_ll - s_l * s_l
    if n < 6 or det <= 0:
        return np.nan, np.nan, np.inf, np.inf, np.inf
    a = (n * s_ly - s_l * s_y) / det  # y = a * lever + c, c = -b
    c = (s_y - a * s_l) / n
    ss = 0.0
    for i in range(y.shape[0]):
        if keep[i]:
            r = y[i] - (a * lever[i] + c)
            ss += r * r
    return a, -c, np.sqrt(ss / n), n / det, s_ll / det


@numba.njit(cache=True, nogil=True, error_model="numpy")
def robust_fit(y, lever, rounds, k_sigma, out):
    """Robust fit of y = vP * lever - wP: ``rounds`` refits without the residuals beyond ``k_sigma``
    robust sigmas; out[:] = vP, wP, se(vP), se(wP), pixels kept, RMS residual (same units as y)."""
    m = y.shape[0]
    keep = np.ones(m, np.bool_)
    resid = np.empty(m)
    for _ in range(rounds):
        a, b, _rms, _va, _vb = _solve(y, lever, keep)
        if not np.isfinite(a):
            break
        kept = np.empty(int(keep.sum()))
        j = 0
        for i in range(m):
            resid[i] = abs(y[i] - (a * lever[i] - b))
            if keep[i]:
                kept[j] = resid[i]
                j += 1
        scale = 1.4826 * np.median(kept) + 1e-12
        for i in range(m):
            keep[i] = resid[i] <= k_sigma * scale
    a, b, rms, va, vb = _solve(y, lever, keep)
    out[0], out[1] = a, b
    out[2], out[3] = np.sqrt(va) * rms, np.sqrt(vb) * rms
    out[4], out[5] = keep.sum() if np.isfinite(a) else 0.0, rms


@numba.njit(cache=True, nogil=True, error_model="numpy")
def flow_pair(t, p, edges, lever_of_range, r_min, log_span, cw, max_shift, window, texture_min, distinct_ratio, out):
    """One pair's witness: t, p (H, W) float32 normalised log range, ``edges`` the sector column bounds,
    ``lever_of_range`` (H, W) sin(azimuth) / cos(elevation).  out[:] = vP, wP, se(vP), se(wP),
    pixels kept, RMS residual [columns], out-of-range share, matched pixels."""
    rows, cols = t.shape
    shift = np.zeros((rows, cols))
    flags = np.zeros((rows, cols), np.uint8)
    for s in range(edges.shape[0] - 1):
        c0, c1 = edges[s], edges[s + 1]
        match_sector(
            np.ascontiguousarray(t[:, c0:c1]),
            np.ascontiguousarray(p[:, c0:c1]),
            max_shift,
            window,
            texture_min,
            distinct_ratio,
            shift[:, c0:c1],
            flags[:, c0:c1],
        )
    n_ok = n_structured = n_edge = 0
    for h in range(rows):
        for w in range(cols):
            f = flags[h, w]
            n_ok += (f & MATCHED) > 0
            n_structured += (f & STRUCTURED) > 0
            n_edge += (f & AT_EDGE) > 0
    y, lever = np.empty(n_ok), np.empty(n_ok)
    j = 0
    for h in range(rows):
        for w in range(cols):
            if flags[h, w] & MATCHED:
                y[j] = shift[h, w] * cw
                lever[j] = lever_of_range[h, w] / (r_min * np.exp(t[h, w] * log_span))
                j += 1
    fit = np.zeros(6)
    robust_fit(y, lever, 3, 3.0, fit)
    out[:6] = fit
    out[5] = fit[5] / cw
    out[6] = n_edge / max(n_structured, 1)
    out[7] = n_ok
