"""The paper's data image (section III), exactly as docs/conventions.md defines it.

A scan (N, >=3) of x, y, z in the sensor frame becomes a float32 image
(n_rows, n_cols) of log-normalised ranges in [0, 1]: rows are 2-degree
elevation bands from +4 down to -12 degrees, columns are 1-degree azimuth
bins over the two lateral 150-degree sectors, each pixel holds the nearest
return, empty pixels are filled by linear interpolation along the row inside
each sector.  Pure numpy-in, numpy-out; no I/O.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from lidarodom.image._kernel import bin_and_fill, gather_candidates

__all__ = [
    "ImageSpec",
    "PAPER_SPEC",
    "SPECS",
    "get_spec",
    "list_specs",
    "make_image",
    "make_pair",
    "mirror_image",
    "check_points",
    "field_of_view_mask",
    "row_point_counts",
]


class ImageSpec(BaseModel):
    """Every number of the data image; the defaults are the paper's (spec ``paper``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "paper"
    r_min: float = Field(1.0, gt=0, description="points nearer than this are dropped [m]")
    r_max: float = Field(100.0, description="ranges are clipped to this; empty rows get it [m]")
    elevation_top_deg: float = Field(4.0, description="upper edge of row 0 [deg]")
    row_height_deg: float = Field(2.0, gt=0)
    n_rows: int = Field(8, gt=0)
    column_width_deg: float = Field(1.0, gt=0)
    sectors_deg: tuple[tuple[float, float], ...] = Field(
        ((15.0, 165.0), (195.0, 345.0)),
        description="half-open azimuth intervals [start, stop) in [0, 360], left to right in the image",
    )

    @model_validator(mode="after")
    def _check(self) -> ImageSpec:
        if not self.r_max > self.r_min:
            raise ValueError(f"r_max ({self.r_max}) must exceed r_min ({self.r_min})")
        bottom = self.elevation_top_deg - self.n_rows * self.row_height_deg
        if not (-90.0 <= bottom < self.elevation_top_deg <= 90.0):
            raise ValueError("the rows must lie between -90 and +90 degrees of elevation")
        if not self.sectors_deg:
            raise ValueError("at least one azimuth sector is needed")
        previous_stop = 0.0
        for start, stop in self.sectors_deg:
            if not (previous_stop <= start < stop <= 360.0):
                raise ValueError(
                    f"sectors must be increasing, non-overlapping intervals in [0, 360]; got {self.sectors_deg}"
                )
            cols = (stop - start) / self.column_width_deg
            if abs(cols - round(cols)) > 1e-9:
                raise ValueError(
                    f"sector ({start}, {stop}) is not a whole number of {self.column_width_deg}-degree columns"
                )
            previous_stop = stop
        return self

    @property
    def sector_columns(self) -> tuple[int, ...]:
        return tuple(int(round((b - a) / self.column_width_deg)) for a, b in self.sectors_deg)

    @property
    def n_cols(self) -> int:
        return sum(self.sector_columns)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_rows, self.n_cols)

    @property
    def is_mirror_symmetric(self) -> bool:
        """True when y -> -y (azimuth a -> 360 - a) maps the columns onto their reverse."""
        mirrored = sorted((360.0 - b, 360.0 - a) for a, b in self.sectors_deg)
        return np.allclose(mirrored, sorted(self.sectors_deg))

    def row_centres_deg(self) -> np.ndarray:
        return self.elevation_top_deg - (np.arange(self.n_rows) + 0.5) * self.row_height_deg

    def column_centres_deg(self) -> np.ndarray:
        """Azimuth at the centre of every column, in image order."""
        parts = [
            a + (np.arange(n) + 0.5) * self.column_width_deg for (a, _), n in zip(self.sectors_deg, self.sector_columns)
        ]
        return np.concatenate(parts)

    def normalise(self, ranges: np.ndarray) -> np.ndarray:
        """Step 6: ``clip((ln r - ln r_min) / (ln r_max - ln r_min), 0, 1)``."""
        r = np.asarray(ranges, dtype=np.float64)
        v = (np.log(r) - math.log(self.r_min)) / (math.log(self.r_max) - math.log(self.r_min))
        return np.clip(v, 0.0, 1.0)

    def denormalise(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalise` (ranges in metres) for values in [0, 1]."""
        v = np.asarray(values, dtype=np.float64)
        return np.exp(math.log(self.r_min) + v * (math.log(self.r_max) - math.log(self.r_min)))


PAPER_SPEC = ImageSpec()

SPECS: dict[str, ImageSpec] = {
    "paper": PAPER_SPEC,
    # All 16 VLP-16 beams, one per 2-degree row (+15 ... -15 deg).
    "vlp16_rows": ImageSpec(name="vlp16_rows", elevation_top_deg=16.0, n_rows=16),
    # The paper's rows over the full revolution, front and rear wedges included.
    "full360": ImageSpec(name="full360", sectors_deg=((0.0, 360.0),)),
    # The paper's field of view at twice the horizontal resolution.
    "half_degree": ImageSpec(name="half_degree", column_width_deg=0.5),
}


def list_specs() -> list[str]:
    return list(SPECS)


def get_spec(name: str) -> ImageSpec:
    try:
        return SPECS[name]
    except KeyError:
        raise ValueError(f"unknown image spec {name!r}; known: {', '.join(SPECS)}") from None


def check_points(points: np.ndarray, *, name: str = "points") -> np.ndarray:
    """Validate a scan: a float32/float64 array (N, >=3). Returns it unchanged."""
    if not isinstance(points, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array (N, >=3) of float32 or float64, got {type(points).__name__}")
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"{name}: expected shape (N, >=3) with columns x, y, z, got {points.shape}")
    if points.dtype not in (np.float32, np.float64):
        raise ValueError(f"{name}: expected dtype float32 or float64, got {points.dtype}")
    return points


def make_image(points: np.ndarray, *, spec: ImageSpec = PAPER_SPEC) -> np.ndarray:
    """Data image of one scan: float32 (spec.n_rows, spec.n_cols), values in [0, 1].

    ``points`` is (N, >=3) float32 or float64, x, y, z in metres in the sensor
    frame; further columns (intensity, time) are ignored.  Non-finite points
    and points nearer than ``spec.r_min`` are dropped.  An empty scan, or one
    without a valid point, gives the all-``r_max`` image (all ones).

    Angles are computed in the input's precision with numpy's vectorised
    ``arctan2`` (float32 for KITTI-style scans), the binning, minimum and
    interpolation in one compiled pass; only points within about 1e-5 degree
    of a bin edge can land differently from a float64 computation.
    """
    check_points(points)
    ranges = np.full(spec.shape, np.inf)
    if points.shape[0]:
        n, (xs, ys, zs, rho2s, r2s, *outputs) = _candidates(points, spec)
        rhos, elevation, azimuth, rs = (buf[:n] for buf in outputs)
        # Vectorised roots and trigonometry (SIMD in numpy) beat scalar calls in the loop 5x.
        np.sqrt(rho2s[:n], out=rhos)
        np.arctan2(zs[:n], rhos, out=elevation)
        np.arctan2(ys[:n], xs[:n], out=azimuth)
        np.sqrt(r2s[:n], out=rs)
        starts = np.array([a for a, _ in spec.sectors_deg], dtype=np.float64)
        stops = np.array([b for _, b in spec.sectors_deg], dtype=np.float64)
        offsets = np.concatenate([[0], np.cumsum(spec.sector_columns)]).astype(np.int64)
        bin_and_fill(
            rs,
            elevation,
            azimuth,
            ranges,
            spec.r_max,
            spec.elevation_top_deg,
            spec.row_height_deg,
            spec.column_width_deg,
            starts,
            stops,
            offsets,
        )
    else:
        ranges[:] = spec.r_max
    return spec.normalise(ranges).astype(np.float32)


_BAND_MARGIN_DEG = 0.01  # the prefilter's band is widened; the exact row test uses the angle
_scratch = threading.local()


def _scratch_buffers(m: int, dtype: np.dtype) -> tuple[np.ndarray, ...]:
    """Per-thread scratch buffers reused across calls.

    A fresh megabyte-sized array is a fresh mmap whose first touch costs a
    page fault per 4 kB: for a 120k-point scan that was a third of the time.
    """
    key = np.dtype(dtype).str
    cached = getattr(_scratch, key, None)
    if cached is None or cached[0].shape[0] < m:
        size = max(m, 1 << 15)
        cached = tuple(np.empty(size, dtype=dtype) for _ in range(9))
        setattr(_scratch, key, cached)
    return cached


def _candidates(points: np.ndarray, spec: ImageSpec) -> tuple[int, tuple[np.ndarray, ...]]:
    """Points that may land in a row: contiguous x, y, z, rho² and r² in the input's precision,
    followed by four output buffers of the same size (rho, elevation, azimuth, r)."""
    top = min(spec.elevation_top_deg + _BAND_MARGIN_DEG, 89.999)
    bottom = max(spec.elevation_top_deg - spec.n_rows * spec.row_height_deg - _BAND_MARGIN_DEG, -89.999)
    buffers = _scratch_buffers(points.shape[0], points.dtype)
    n = gather_candidates(points, spec.r_min, math.tan(math.radians(top)), math.tan(math.radians(bottom)), *buffers[:5])
    return n, buffers


def _fov_rows(points: np.ndarray, spec: ImageSpec) -> tuple[np.ndarray, np.ndarray]:
    """(row (N,) float, mask (N,) bool of the points the data image of ``spec`` uses)."""
    check_points(points)
    p = points[:, :3].astype(np.float64)
    with np.errstate(invalid="ignore"):
        r = np.sqrt((p**2).sum(axis=1))
        e = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))
        a = np.degrees(np.arctan2(p[:, 1], p[:, 0])) % 360.0
        row = np.floor((spec.elevation_top_deg - e) / spec.row_height_deg)
        keep = np.isfinite(r) & (r >= spec.r_min) & (row >= 0) & (row < spec.n_rows)
        in_sector = np.zeros(len(p), dtype=bool)
        for start, stop in spec.sectors_deg:
            in_sector |= (a >= start) & (a < stop)
    return row, keep & in_sector


def field_of_view_mask(points: np.ndarray, *, spec: ImageSpec = PAPER_SPEC) -> np.ndarray:
    """Boolean (N,): the points that the data image of ``spec`` uses (rows, sectors, r_min).

    For giving a classical method (ICP) exactly the field of view the network sees.
    """
    return _fov_rows(points, spec)[1]


def row_point_counts(points: np.ndarray, *, spec: ImageSpec = PAPER_SPEC) -> np.ndarray:
    """Points (int64, (n_rows,)) of a scan inside each row's elevation band, over both sectors.

    A row that stays at 0 over many scans is outside the sensor's elevation band: its
    pixels would all be "no return", which the network never saw in training.
    """
    row, used = _fov_rows(points, spec)
    return np.bincount(row[used].astype(np.int64), minlength=spec.n_rows)


def make_pair(image_t: np.ndarray, image_t_minus_1: np.ndarray) -> np.ndarray:
    """Network input of one transition: float32 (2, H, W), channel 0 = t, channel 1 = t-1."""
    a, b = np.asarray(image_t), np.asarray(image_t_minus_1)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"expected two images of the same shape (H, W), got {a.shape} and {b.shape}")
    return np.stack([a, b]).astype(np.float32, copy=False)


def mirror_image(image: np.ndarray) -> np.ndarray:
    """The mirror function: the world reflected across the vehicle's x axis (y -> -y).

    With the column order of a mirror-symmetric spec (the paper's) this is a
    flip of the columns, ``image[..., ::-1]``, for an image (H, W), a pair
    (2, H, W) or a batch (B, 2, H, W).  The label becomes (speed, -yaw rate).
    """
    arr = np.asarray(image)
    if arr.ndim < 2:
        raise ValueError(f"expected an image (..., H, W), got shape {arr.shape}")
    return np.ascontiguousarray(arr[..., ::-1])
