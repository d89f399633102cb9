"""Ground-truth streams (speedometer, gyro, OXTS, odometry topics) and their CSV form.

A stream is sampled signals ``speed(t)`` [m/s] and ``yaw_rate(t)`` [rad/s]; the
label of a transition (t_{k}, t_{k+1}] is the exact mean of the linearly
interpolated signal over it (``lidarodom.labels.mean_over_intervals``).  A
transition that the stream does not cover, or that spans a hole in it longer
than ``max_gap_s``, gets NaN: it is skipped and counted, never extrapolated.

CSV files state their units in the header.  Recognised columns (case-insensitive):

- time: ``t``, ``time``, ``timestamp``, ``stamp`` [s] (optionally ``t_s``, ``time[s]``)
- speed: ``speed`` or ``speed_mps``/``speed[m/s]`` [m/s], ``speed_kmh``/``speed[km/h]`` [km/h]
- yaw rate: ``yaw_rate`` or ``yaw_rate_rads``/``yaw_rate[rad/s]`` [rad/s],
  ``yaw_rate_degs``/``yaw_rate[deg/s]`` [deg/s]

Bare names are SI, as the simulator's ``imu.csv`` writes them.  Other columns are ignored.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.sources.base import SourceError, TransitionLabels, check_times
from lidarodom.units import MPS_TO_KMH

__all__ = ["GroundTruthStream", "read_gt_csv"]

_TIME_NAMES = {"t", "time", "timestamp", "stamp"}
_UNIT_FACTORS = {
    "speed": {
        "": 1.0,
        "mps": 1.0,
        "ms": 1.0,
        "m/s": 1.0,
        "kmh": 1 / MPS_TO_KMH,
        "km/h": 1 / MPS_TO_KMH,
        "kph": 1 / MPS_TO_KMH,
    },
    "yaw_rate": {"": 1.0, "rads": 1.0, "rad/s": 1.0, "degs": np.pi / 180, "deg/s": np.pi / 180},
    "t": {"": 1.0, "s": 1.0},
}


@dataclass(frozen=True)
class GroundTruthStream:
    """Samples ``t`` [s] (increasing) of ``speed`` [m/s] and ``yaw_rate`` [rad/s]."""

    t: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    source: str
    max_gap_s: float = 0.25

    def labels_for(self, times: np.ndarray) -> TransitionLabels:
        """Mean speed and yaw rate over each (times[k], times[k+1]]; NaN where not covered."""
        from lidarodom.labels import mean_over_intervals

        edges = np.asarray(times, dtype=np.float64)
        speed = np.full(max(len(edges) - 1, 0), np.nan)
        yaw = speed.copy()
        ok = self._covered(edges)
        # mean_over_intervals needs every edge inside the samples: feed it each run of
        # consecutive covered intervals separately.
        idx = np.flatnonzero(ok)
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []:
            run_edges = edges[run[0] : run[-1] + 2]
            speed[run] = mean_over_intervals(self.t, self.speed, run_edges)
            yaw[run] = mean_over_intervals(self.t, self.yaw_rate, run_edges)
        return TransitionLabels(speed, yaw, self.source)

    def _covered(self, edges: np.ndarray) -> np.ndarray:
        """Per interval: inside the samples and free of holes longer than ``max_gap_s``."""
        if len(self.t) < 2 or len(edges) < 2:
            return np.zeros(max(len(edges) - 1, 0), dtype=bool)
        lo, hi = edges[:-1], edges[1:]
        inside = (lo >= self.t[0]) & (hi <= self.t[-1])
        gaps = np.flatnonzero(np.diff(self.t) > self.max_gap_s)
        if not gaps.size:
            return inside
        # A hole (t[g], t[g+1]) spoils every interval overlapping it.  Holes are disjoint and
        # sorted: only the last one starting before an interval's end can overlap it.
        starts, ends = self.t[gaps], self.t[gaps + 1]
        last = np.searchsorted(starts, hi, side="left") - 1
        overlaps = (last >= 0) & (ends[np.maximum(last, 0)] > lo)
        return inside & ~overlaps


def _parse_column(name: str, quantities: dict[str, str]) -> tuple[str, float] | None:
    """Column header -> (quantity, factor to SI), or None when it is not one we read.

    ``quantities`` maps the column base names to read (e.g. ``speed_true``) to the
    quantity.  A unit in brackets that we do not know is an error; an unknown suffix
    (``speed_true`` when reading ``speed``) is another column.
    """
    raw = name.strip().lower()
    m = re.fullmatch(r"([a-z_ ]+?)\s*(?:\[([^\]]*)\]|\(([^)]*)\))?", raw)
    if not m:
        return None
    base, bracket = m.group(1).strip().replace(" ", "_"), (m.group(2) or m.group(3) or "").strip()
    for column, quantity in sorted(quantities.items(), key=lambda kv: -len(kv[0])):
        if quantity == "t" and base in _TIME_NAMES | {f"{n}_s" for n in _TIME_NAMES}:
            return "t", 1.0
        if base != column and not base.startswith(column + "_"):
            continue
        suffix = bracket or base[len(column) + 1 :]
        factors = _UNIT_FACTORS[quantity]
        if suffix in factors:
            return quantity, factors[suffix]
        if bracket:
            raise SourceError(f"column '{name}': unknown unit '{suffix}' (known: {sorted(factors)})")
    return None


def read_gt_csv(
    path: str | Path, *, source: str = "csv", max_gap_s: float = 0.25, columns: tuple[str, str] = ("speed", "yaw_rate")
) -> GroundTruthStream:
    """Read a CSV of time, speed and yaw rate (units from the header) into SI.

    ``columns`` names the speed and yaw-rate columns (without unit suffix).
    """
    quantities = {"t": "t", columns[0]: "speed", columns[1]: "yaw_rate"}
    path = Path(path)
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise SourceError(f"{path}: empty file, expected a header with t, speed, yaw_rate") from None
        columns: dict[str, tuple[int, float]] = {}
        for j, name in enumerate(header):
            try:
                parsed = _parse_column(name, quantities)
            except SourceError as exc:
                raise SourceError(f"{path}: {exc}") from None
            if parsed and parsed[0] not in columns:
                columns[parsed[0]] = (j, parsed[1])
        missing = {"t", "speed", "yaw_rate"} - set(columns)
        if missing:
            raise SourceError(f"{path}: header {header} lacks column(s) {sorted(missing)}")
        rows = [r for r in reader if r and any(c.strip() for c in r)]
    try:
        data = np.array([[float(r[columns[q][0]]) for q in ("t", "speed", "yaw_rate")] for r in rows])
    except (ValueError, IndexError) as exc:
        raise SourceError(f"{path}: unreadable row ({exc})") from None
    if data.size == 0:
        raise SourceError(f"{path}: no ground-truth rows")
    data = data * np.array([columns[q][1] for q in ("t", "speed", "yaw_rate")])
    t = check_times(data[:, 0], where=f"{path} (ground truth, row index)")
    for k, q in ((1, "speed"), (2, "yaw_rate")):
        bad = np.flatnonzero(~np.isfinite(data[:, k]))
        if bad.size:
            raise SourceError(f"{path}: row {int(bad[0]) + 2}: {q} is not finite")
    return GroundTruthStream(t, data[:, 1], data[:, 2], source, max_gap_s)
