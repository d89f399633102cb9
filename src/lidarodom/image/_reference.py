"""A straightforward numpy data image, float64 throughout (``np.minimum.at`` + ``np.interp``).

It is the yardstick of the fast path in :mod:`lidarodom.image`: the tests
compare the two, and the benchmark times both in the same run.  Not used by
the library otherwise.
"""

from __future__ import annotations

import numpy as np

from lidarodom.image import PAPER_SPEC, ImageSpec, check_points


def make_image_reference(points: np.ndarray, *, spec: ImageSpec = PAPER_SPEC) -> np.ndarray:
    check_points(points)
    p = points[:, :3].astype(np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    r = np.sqrt((p**2).sum(axis=1))
    keep = r >= spec.r_min
    p, r = p[keep], np.minimum(r[keep], spec.r_max)
    e = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))
    a = np.degrees(np.arctan2(p[:, 1], p[:, 0])) % 360.0
    row = np.floor((spec.elevation_top_deg - e) / spec.row_height_deg).astype(np.int64)
    col = np.full(len(p), -1, dtype=np.int64)
    offset = 0
    for (start, stop), n in zip(spec.sectors_deg, spec.sector_columns):
        inside = (a >= start) & (a < stop)
        col[inside] = offset + np.minimum(np.floor((a[inside] - start) / spec.column_width_deg), n - 1).astype(np.int64)
        offset += n
    ok = (row >= 0) & (row < spec.n_rows) & (col >= 0)
    ranges = np.full(spec.shape, np.inf)
    np.minimum.at(ranges, (row[ok], col[ok]), r[ok])
    offset = 0
    for n in spec.sector_columns:
        for i in range(spec.n_rows):
            seg = ranges[i, offset : offset + n]
            valid = np.isfinite(seg)
            if valid.any():
                idx = np.arange(n)
                seg[:] = np.interp(idx, idx[valid], seg[valid])
            else:
                seg[:] = spec.r_max
        offset += n
    return spec.normalise(ranges).astype(np.float32)
