"""Baselines on the same transitions as the network: KISS-ICP, constant velocity, zero motion.

:func:`run_baselines` runs them on exactly the transitions of an evaluation table. KISS-ICP
needs the raw scans, which a store does not keep: they are read again from the source
recorded in each stored sequence's provenance.

Each returns per-transition mean speed [m/s] and yaw rate [rad/s] for a
sequence of N scans (N-1 transitions), comparable one to one with the
labels and the network's predictions.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from lidarodom.data.store import Store
from lidarodom.image import ImageSpec, field_of_view_mask
from lidarodom.labels import check_times, motion_from_poses
from lidarodom.optional import require
from lidarodom.sources import open_source

__all__ = [
    "BaselineResult",
    "kiss_icp_motion",
    "kiss_pipeline",
    "constant_velocity",
    "zero_motion",
    "list_baselines",
    "run_baselines",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BaselineResult:
    name: str
    speed: np.ndarray  # (N-1,) m/s
    yaw_rate: np.ndarray  # (N-1,) rad/s
    ms_per_frame: float


def list_baselines() -> list[str]:
    return ["kiss-icp", "kiss-icp-fov", "constant", "zero"]


def zero_motion(n_transitions: int) -> BaselineResult:
    """The floor of floors: the vehicle never moves."""
    z = np.zeros(n_transitions)
    return BaselineResult("zero", z, z.copy(), 0.0)


def constant_velocity(true_speed: np.ndarray, true_yaw_rate: np.ndarray) -> BaselineResult:
    """Predict each transition with the previous transition's ground truth (the first with zero).

    A floor a model must beat: it has perfect knowledge one step late.
    """
    v, w = np.asarray(true_speed, float), np.asarray(true_yaw_rate, float)
    return BaselineResult("constant", np.concatenate([[0.0], v[:-1]]), np.concatenate([[0.0], w[:-1]]), 0.0)


def kiss_pipeline(max_range: float, min_range: float):
    """A fresh KISS-ICP pipeline in this project's one configuration (the baseline's and the adapt teacher's).

    One place, so the teacher that labels recordings and the baseline it is compared with
    register scans alike: no deskew (scans carry no per-point times), KISS-ICP's own voxel
    rule, one thread (the figures are timed per scan).
    """
    purpose = "the KISS-ICP baseline needs kiss-icp"
    KISSConfig = require("kiss_icp.config", extra="baseline", purpose=purpose).KISSConfig
    KissICP = require("kiss_icp.kiss_icp", extra="baseline", purpose=purpose).KissICP
    config = KISSConfig()
    config.data.max_range, config.data.min_range = float(max_range), float(min_range)
    config.data.deskew = False  # scans carry no per-point times here
    config.mapping.voxel_size = float(max_range / 100.0)  # KISS-ICP's own default rule
    config.registration.max_num_threads = 1
    return KissICP(config)


def kiss_icp_motion(
    scans: Iterable[np.ndarray],
    times: np.ndarray,
    *,
    fov: ImageSpec | None = None,
    max_range: float = 100.0,
    min_range: float = 1.0,
) -> BaselineResult:
    """Run KISS-ICP over a sequence of scans and convert its poses into per-transition motion.

    ``fov``: when given, each scan is cut to the field of view of that
    ImageSpec (the paper's two lateral sectors and 8 rows) before
    registration, so ICP sees what the network sees.
    """
    t = check_times(times)
    icp = kiss_pipeline(max_range, min_range)
    poses, elapsed = [], 0.0
    for _k, scan in enumerate(scans):
        pts = np.asarray(scan)[:, :3].astype(np.float64)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if fov is not None:
            pts = pts[field_of_view_mask(pts, spec=fov)]
        start = time.perf_counter()
        icp.register_frame(np.ascontiguousarray(pts), np.zeros(len(pts)))
        elapsed += time.perf_counter() - start
        poses.append(icp.last_pose.copy())
    if len(poses) != len(t):
        raise ValueError(f"got {len(poses)} scans but {len(t)} times")
    speed, yaw_rate = motion_from_poses(np.stack(poses), t)
    name = "kiss-icp-fov" if fov is not None else "kiss-icp"
    return BaselineResult(name, speed, yaw_rate, 1e3 * elapsed / max(len(poses), 1))


def scans_of(store: Store, name: str) -> tuple[Iterator[np.ndarray], np.ndarray, np.ndarray]:
    """Raw scans (streamed: one in memory at a time), times and frame numbers of stored sequence
    ``name``, re-read from its source."""
    stored = store.sequence(name)
    path, fmt = stored.entry.get("path"), stored.entry.get("format")
    if not path or not fmt:
        raise ValueError(f"{store.root}: sequence {name!r} records no source; KISS-ICP needs the raw scans")
    matches = [s for s in open_source(path, fmt) if s.name == stored.name]
    if not matches:
        raise ValueError(f"{path}: no sequence {stored.name!r} any more; KISS-ICP needs the raw scans")
    source = matches[0]
    index_of = {int(f): i for i, f in enumerate(source.frame_numbers)}
    frames = np.asarray(stored.frames)
    missing = [int(f) for f in frames if int(f) not in index_of]
    if missing:
        raise ValueError(f"{path}: sequence {stored.name!r} lacks frames {missing[:5]} of the store; rebuild it")
    scans = (source.read_points(index_of[int(f)]) for f in frames)
    return scans, np.asarray(stored.times), frames


def _kiss_for_table(store: Store, table: dict, fov: ImageSpec | None, timings: list[float]) -> np.ndarray:
    """(N, 2) KISS-ICP motion for every row of the table (NaN where it has no transition)."""
    out = np.full((len(table["sequence"]), 2), np.nan)
    for name in dict.fromkeys(table["sequence"].tolist()):
        scans, times, frames = scans_of(store, name)
        result = kiss_icp_motion(scans, times, fov=fov)
        timings.append(result.ms_per_frame)
        transition_of = {int(f): k for k, f in enumerate(frames[1:])}  # frame at t -> transition index
        rows = np.flatnonzero(table["sequence"] == name)
        for r in rows:
            k = transition_of.get(int(table["frame"][r]))
            if k is not None:
                out[r] = (result.speed[k], result.yaw_rate[k])
    return out


def _constant_for_table(table: dict) -> np.ndarray:
    out = np.zeros_like(table["truth"])
    for name in dict.fromkeys(table["sequence"].tolist()):
        rows = np.flatnonzero(table["sequence"] == name)
        cv = constant_velocity(table["truth"][rows, 0], table["truth"][rows, 1])
        out[rows] = np.stack([cv.speed, cv.yaw_rate], axis=1)
    return out


def run_baselines(
    store: Store, table: dict, names: list[str], *, spec: ImageSpec, on_step: Callable[[str], None] | None = None
) -> dict[str, tuple[np.ndarray, float]]:
    """``{name: ((N, 2) SI predictions, ms per frame)}`` for each requested baseline."""
    results = {}
    for name in names:
        if on_step:
            on_step(name)
        if name == "zero":
            z = zero_motion(len(table["truth"]))
            results[name] = (np.stack([z.speed, z.yaw_rate], axis=1), 0.0)
        elif name == "constant":
            results[name] = (_constant_for_table(table), 0.0)
        elif name in ("kiss-icp", "kiss-icp-fov"):
            timings: list[float] = []
            pred = _kiss_for_table(store, table, spec if name == "kiss-icp-fov" else None, timings)
            results[name] = (pred, float(np.mean(timings)) if timings else float("nan"))
        else:
            raise ValueError(f"unknown baseline {name!r}; known: kiss-icp, kiss-icp-fov, constant, zero")
    return results
