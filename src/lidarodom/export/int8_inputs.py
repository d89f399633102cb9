"""Calibration inputs for int8 quantisation: pairs from a store, or synthetic street scans."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec, make_image, make_pair

__all__ = ["CalibrationError", "store_calibration_pairs", "synthetic_pairs", "synthetic_scan"]


class CalibrationError(LidarodomError, ValueError):
    """The calibration store is missing, not a store, or holds no pairs of the model's spec."""


def synthetic_scan(
    rng: np.random.Generator, *, shift_m: float = 0.0, yaw_rad: float = 0.0, n_azimuth: int = 1800
) -> np.ndarray:
    """A VLP-16-like scan (N, 3) of a street: ground, building walls left and right with recesses, parked cars.

    Only for calibration and tests when no recorded scans are at hand: the ranges and
    the image's structure are realistic, the scene is not.  ``shift_m``/``yaw_rad``
    move the sensor forward/turn it, so consecutive scans form a plausible pair.
    """
    elev = np.radians(np.arange(-15.0, 16.0, 2.0))
    az = np.radians(np.arange(n_azimuth) * 360.0 / n_azimuth + rng.uniform(0, 360.0 / n_azimuth))
    seed = int(rng.integers(1 << 30))
    r = _street_ranges(_directions(az + yaw_rad, elev), np.random.default_rng(seed), shift_m)  # world rays
    r *= 1.0 + rng.normal(0, 0.002, r.shape)
    return (_directions(az, elev) * r[:, None]).astype(np.float32)  # sensor frame


def _directions(az: np.ndarray, elev: np.ndarray) -> np.ndarray:
    a, e = np.meshgrid(az, elev, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def _street_ranges(d: np.ndarray, rng: np.random.Generator, shift_m: float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(d[:, 2] < -1e-3, -1.8 / d[:, 2], np.inf)
        r = ground
        for side in (1.0, -1.0):
            wall = rng.uniform(6.0, 12.0)
            along = np.where(side * d[:, 1] > 1e-3, wall / (side * d[:, 1]), np.inf)
            x_hit = along * d[:, 0] + shift_m
            recess = (np.floor(x_hit / rng.uniform(4.0, 9.0)) % 3 == 0) * rng.uniform(1.0, 3.0)
            r = np.minimum(r, along * (wall + recess) / wall)
            car_dist = wall * rng.uniform(0.3, 0.5)
            car = np.where(side * d[:, 1] > 1e-3, car_dist / (side * d[:, 1]), np.inf)
            hit_car = (np.abs(car * d[:, 2] + 1.0) < 0.75) & (np.sin((car * d[:, 0] + shift_m) * 0.6) > 0.2)
            r = np.minimum(r, np.where(hit_car, car, np.inf))
    return np.where(np.isfinite(r), np.minimum(r, 120.0), 0.0)


def synthetic_pairs(spec: ImageSpec, n: int, *, seed: int = 0) -> np.ndarray:
    """``n`` network inputs (n, 2, H, W) from pairs of :func:`synthetic_scan` 0.1 s apart at 0-30 m/s.

    Up to 3 m a scan, past the network's reach: the activation ranges set on them must hold the
    readings of fast pairs (calibrated on 0-15 m/s, the int8 graph clipped every reading at 1.45 m a
    scan, 52 km/h at 10 Hz, and never refined; BENCHMARKS.md "The speed envelope").
    """
    rng = np.random.default_rng(seed)
    out = np.empty((n, 2, *spec.shape), np.float32)
    for i in range(n):
        scene_seed = int(rng.integers(1 << 30))
        speed, yaw_rate = rng.uniform(0, 30.0), rng.normal(0, 0.2)
        prev = synthetic_scan(np.random.default_rng(scene_seed))
        cur = synthetic_scan(np.random.default_rng(scene_seed), shift_m=speed * 0.1, yaw_rad=yaw_rate * 0.1)
        out[i] = make_pair(make_image(cur, spec=spec), make_image(prev, spec=spec))
    return out


def store_calibration_pairs(store: str | os.PathLike, spec: ImageSpec, n: int = 64) -> np.ndarray:
    """``n`` pairs (n, 2, H, W) spread evenly over a dataset store (its spec must be ``spec``).

    Raises :class:`CalibrationError` (naming the store and what to do) when there are none to take.
    """
    from lidarodom.data.dataset import PairDataset

    root = Path(store)
    if not (root / "store.json").is_file():
        what = "does not exist" if not root.exists() else "is not a lidarodom store (no store.json)"
        raise CalibrationError(
            f"{root}: {what}; calibrate on a dataset store (`lidarodom build {root.name} --out calibration.store` "
            "makes one of a recording), or leave it out to calibrate on synthetic street scans"
        )
    try:
        dataset = PairDataset(root, spec=spec)
    except (ValueError, OSError) as exc:  # the store's own errors name it and the reason
        raise CalibrationError(str(exc)) from None
    if len(dataset) == 0:
        raise CalibrationError(f"{root}: no pairs to calibrate on")
    indices = np.unique(np.linspace(0, len(dataset) - 1, min(n, len(dataset))).astype(int))
    x, _ = dataset.get_batch(indices)
    return np.asarray(x, np.float32)
