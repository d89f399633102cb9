"""The elevation-band check of ``predict`` and ``evaluate``: a sensor must cover the rows of the model's image."""

from __future__ import annotations

import numpy as np

from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec

__all__ = ["ROW_CHECK_SCANS", "ElevationBandError", "check_elevation_band", "check_stored_rows"]

ROW_CHECK_SCANS = 50  # 5 s at 10 Hz: a row empty for that long is outside the sensor's band, not sky


class ElevationBandError(LidarodomError, ValueError):
    """The recording's sensor does not cover rows of the model's data image."""


def check_elevation_band(counts: np.ndarray, spec: ImageSpec, *, where: str, scans: int) -> None:
    """Raise :class:`ElevationBandError` naming the rows of ``spec`` no point fell into over ``scans`` scans."""
    empty = np.flatnonzero(np.asarray(counts) == 0)
    if empty.size == 0 or scans == 0:
        return
    top = spec.elevation_top_deg
    bands = ", ".join(
        f"row {r} ({top - r * spec.row_height_deg:+.0f}..{top - (r + 1) * spec.row_height_deg:+.0f} deg)" for r in empty
    )
    raise ElevationBandError(
        f"{where}: no point in {bands} over the first {scans} scans: the sensor's elevation band does not "
        f"cover the model's rows (spec {spec.name!r}); use a model built for this sensor, or --no-row-check "
        "if the rows are only empty for now (open sky)"
    )


def check_stored_rows(store, seq) -> None:
    """:func:`check_elevation_band` on a stored sequence's first images: a row with no pixel below
    r_max in any of them had no return (a Puck Hi-Res, for one, stops at -10 deg, above the
    ``paper`` spec's last row)."""
    from lidarodom.data.store import decode_images

    first = decode_images(np.asarray(seq.images[:ROW_CHECK_SCANS]))  # (n, rows, cols) in [0, 1]
    with_return = (first < 1.0).any(axis=2).sum(axis=0)  # (rows,) scans with a return in each row
    where = f"{store.root}: sequence {store.label(seq)}"
    check_elevation_band(with_return, store.spec, where=where, scans=len(first))
