"""Ground truth from the GPRMC sentences that Velodyne position packets carry (GNSS, ~1 Hz).

GPRMC gives speed over ground (knots) and course over ground (degrees clockwise from
north) with a UTC time.  Speed is taken as is; the yaw rate is the rate of change of
the course between consecutive fixes (heading = -course, counter-clockwise), placed
at their mid-time, and only where both fixes move faster than ``min_course_speed_mps``
(the course of a standing receiver is noise).  Coarse by nature: GNSS at 1 Hz smooths
everything faster than a second, and course rate equals yaw rate only without side
slip.  Use it when nothing better was recorded.
"""

from __future__ import annotations

import datetime as dt
import logging
from pathlib import Path

import numpy as np

from lidarodom.sources.base import SourceError, TransitionLabels
from lidarodom.sources.streams import GroundTruthStream

__all__ = ["parse_gprmc", "GprmcGroundTruth"]

log = logging.getLogger(__name__)
KNOT_MPS = 1852.0 / 3600.0


def parse_gprmc(sentence: str) -> tuple[float, float, float] | None:
    """``$GPRMC,...`` -> (UTC epoch seconds, speed m/s, course deg), or None if not a valid fix."""
    body = sentence.strip().split("*")[0]
    fields = body.split(",")
    if len(fields) < 10 or not fields[0].endswith("RMC") or fields[2] != "A":
        return None
    try:
        hms, date = fields[1], fields[9]
        yy = int(date[4:6])
        year = (1900 if yy >= 80 else 2000) + yy  # two-digit years: GPS began in 1980
        day = dt.datetime(year, int(date[2:4]), int(date[0:2]), int(hms[0:2]), int(hms[2:4]), tzinfo=dt.UTC)
        t = day.timestamp() + float(hms[4:])
        speed = float(fields[7] or "nan") * KNOT_MPS
        course = float(fields[8] or "nan")
    except (ValueError, IndexError):
        return None
    return t, speed, course


class GprmcGroundTruth:
    """Speed and course-rate streams from a list of fixes; labels like a GroundTruthStream."""

    def __init__(
        self,
        fixes: list[tuple[float, float, float]],
        *,
        where: Path,
        min_course_speed_mps: float = 1.0,
        max_gap_s: float = 2.5,
    ) -> None:
        t, speed, course = (np.array(c, dtype=np.float64) for c in zip(*fixes)) if fixes else ([],) * 3
        t, first = np.unique(np.asarray(t), return_index=True)  # position packets repeat each fix
        if len(t) < 2:
            raise SourceError(f"{where}: fewer than two valid GPRMC fixes in the position packets")
        speed, course = np.asarray(speed)[first], np.asarray(course)[first]
        ok = np.isfinite(speed)
        self.speed = GroundTruthStream(t[ok], speed[ok], np.zeros(int(ok.sum())), "gprmc", max_gap_s)
        heading = np.unwrap(-np.radians(np.nan_to_num(course)))
        moving = (speed[:-1] >= min_course_speed_mps) & (speed[1:] >= min_course_speed_mps)
        rate = np.diff(heading) / np.diff(t)
        mid = 0.5 * (t[:-1] + t[1:])
        if moving.sum() >= 2:
            self.yaw = GroundTruthStream(mid[moving], np.zeros(int(moving.sum())), rate[moving], "gprmc", max_gap_s)
        else:
            self.yaw = None
            log.warning("%s: the receiver hardly moves; no yaw rate from GPRMC", where)

    def labels_for(self, times: np.ndarray) -> TransitionLabels:
        speed = self.speed.labels_for(times).speed
        yaw = self.yaw.labels_for(times).yaw_rate if self.yaw else np.full(max(len(times) - 1, 0), np.nan)
        return TransitionLabels(speed, yaw, "gprmc")
