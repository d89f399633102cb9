"""Run the baselines on exactly the transitions of an evaluation table.

KISS-ICP needs the raw scans, which a store does not keep: they are read
again from the source recorded in each stored sequence's provenance.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator

import numpy as np

from lidarodom.data.store import Store
from lidarodom.evaluation.baselines import constant_velocity, kiss_icp_motion, zero_motion
from lidarodom.image import ImageSpec
from lidarodom.sources import open_source

__all__ = ["run_baselines"]

log = logging.getLogger(__name__)


def _scans_of(store: Store, name: str) -> tuple[Iterator[np.ndarray], np.ndarray, np.ndarray]:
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
        scans, times, frames = _scans_of(store, name)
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
