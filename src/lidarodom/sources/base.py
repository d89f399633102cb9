"""The source protocol shared by every reader, and the checks every reader applies.

A *source* is a list of :class:`Sequence` objects.  A sequence is random access:
``len(seq)`` frames, ``seq[i]`` a :class:`Frame` (points, timestamp, frame number),
and ``seq.labels(kept)`` the ground-truth speed and yaw rate of each transition
between consecutive kept frames.  Readers list frames cheaply when opened (file
names, timestamps, ground truth) and read the points only on ``seq[i]``, so a
sequence pickles small and a process pool can share the work.  The members every
reader has are declared once, on :class:`Sequence` (docs/sources.md, "The protocol").

Everything here is SI: metres, seconds, m/s, rad/s.
"""

from __future__ import annotations

import fnmatch
import functools
import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.errors import LidarodomError
from lidarodom.labels import check_times as _check_times
from lidarodom.optional import require

if TYPE_CHECKING:  # streams imports this module: the annotation only, no import cycle
    from lidarodom.sources.streams import GroundTruthStream

__all__ = [
    "Frame",
    "TransitionLabels",
    "LabelLimits",
    "Sequence",
    "SourceError",
    "check_times",
    "check_labels",
    "check_scan_period",
    "clean_points",
    "no_labels",
    "NO_TRUTH",
    "refuse_truth_options",
    "read_number_column",
    "require_extra",
]

log = logging.getLogger(__name__)


class SourceError(LidarodomError, ValueError):
    """A recording cannot be read as asked; the message names file, frame and field."""


@dataclass(frozen=True)
class Frame:
    """One scan: float32 (N, >=3) points x, y, z [m] in the sensor frame, time [s], frame number."""

    points: np.ndarray
    t: float
    frame: int


@dataclass(frozen=True)
class TransitionLabels:
    """Ground truth of the transitions between consecutive kept frames.

    ``speed[k]`` [m/s] and ``yaw_rate[k]`` [rad/s] describe (t_k, t_{k+1}]; NaN where
    the ground truth does not cover the transition (the pair is then skipped and
    counted, never guessed).  ``source`` says where they come from (``imu``,
    ``poses``, ``oxts``, ``csv``, ``topic:/name``...).
    """

    speed: np.ndarray
    yaw_rate: np.ndarray
    source: str


#: The label source of a sequence opened without its ground truth (``truth=False``).
NO_TRUTH = "none"


def no_labels(kept: np.ndarray) -> TransitionLabels:
    """NaN labels for the transitions between ``kept`` frames: what a scans-only sequence knows."""
    n = max(len(kept) - 1, 0)
    return TransitionLabels(np.full(n, np.nan), np.full(n, np.nan), NO_TRUTH)


def refuse_truth_options(truth: bool, *, where: str | Path, **options: tuple[object, object]) -> None:
    """SourceError naming the first option (``name=(value, default)``) that only selects ground truth
    but was given with ``truth=False``: a scans-only reader never honours it, so it must not look honoured.

    None and the default value count as not given.
    """
    if truth:
        return
    for name, (value, default) in options.items():
        if value is not None and value != default:
            raise SourceError(
                f"{where}: option {name}={value!r} selects ground truth, but the recording is opened without "
                "it (truth=False, scans only); leave the option out"
            )


class LabelLimits(BaseModel):
    """Plausibility limits for a road vehicle; a label beyond them is an error.

    They catch ground truth in the wrong units (km/h read as m/s, deg/s read as rad/s):
    a 200 m/s "speed" is never stored as a label.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_speed_mps: float = Field(70.0, gt=0, description="252 km/h")
    max_abs_yaw_rate_rads: float = Field(3.0, gt=0, description="about 172 deg/s")
    min_speed_mps: float = Field(-0.05, description="speeds are magnitudes; small noise tolerated")


def require_extra(module: str, extra: str):
    """Import an optional dependency of a source, or raise ImportError with the install hint."""
    return require(module, extra=extra, purpose=f"this source needs the optional package '{module}'")


#: :func:`lidarodom.labels.check_times` raising :class:`SourceError` (the one implementation)
check_times = functools.partial(_check_times, error=SourceError)


def read_number_column(path: str | Path, *, what: str = "timestamp") -> np.ndarray:
    """One number per line (blank lines ignored) -> float64; SourceError naming the file and the line.

    Unlike ``np.loadtxt`` it says which line holds what, refuses two columns (instead of
    a misleading "duplicate timestamp" later), and an empty file is an error, not a warning.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise SourceError(f"{path}: cannot read ({exc.strerror or exc})") from None
    values = []
    for lineno, line in enumerate(text.splitlines(), 1):
        fields = line.replace(",", " ").split()
        if not fields:
            continue
        if len(fields) != 1:
            raise SourceError(f"{path}: line {lineno}: {len(fields)} columns, expected one {what} per line")
        try:
            values.append(float(fields[0]))
        except ValueError:
            shown = fields[0] if len(fields[0]) <= 20 else fields[0][:20] + "..."
            raise SourceError(f"{path}: line {lineno}: {shown!r} is not a number (one {what} per line)") from None
    if not values:
        raise SourceError(f"{path}: empty, expected one {what} per line")
    return np.array(values, dtype=np.float64)


# Velodyne spinning LiDARs turn at 5-20 Hz (configurable); a median scan period outside
# [0.5 x 1/20, 2 x 1/5] s means the clock is not in seconds.
ROTATION_HZ_RANGE = (5.0, 20.0)


def check_scan_period(times: np.ndarray, *, where: str, frames: np.ndarray | None = None, sensor: str = "") -> None:
    """SourceError when the scan period is implausible for a spinning LiDAR (times in ms or us, not s)."""
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 2:
        return
    steps = np.diff(np.arange(len(t)) if frames is None else np.asarray(frames, dtype=np.float64))
    steps = np.where(steps > 0, steps, 1)
    period = float(np.median(np.diff(t) / steps))
    lo, hi = 0.5 / ROTATION_HZ_RANGE[1], 2.0 / ROTATION_HZ_RANGE[0]
    if lo <= period <= hi:
        return
    who = f"a {sensor}" if sensor else "a spinning LiDAR"
    guess = ""
    if 1e3 * lo <= period <= 1e3 * hi:
        guess = " The times look like milliseconds."
    elif 1e6 * lo <= period <= 1e6 * hi:
        guess = " The times look like microseconds."
    raise SourceError(
        f"{where}: median scan period {period:.6g} s, but {who} turns at {ROTATION_HZ_RANGE[0]:g}-"
        f"{ROTATION_HZ_RANGE[1]:g} Hz ({1 / ROTATION_HZ_RANGE[1]:g}-{1 / ROTATION_HZ_RANGE[0]:g} s a scan).{guess} "
        "Timestamps must be seconds: convert the times file."
    )


def check_labels(
    labels: TransitionLabels, *, where: str, frames: np.ndarray, limits: LabelLimits = LabelLimits()
) -> TransitionLabels:
    """Raise when a finite label is implausible; ``frames`` are the kept frame numbers."""
    for name, values, lo, hi, unit in (
        ("speed", labels.speed, limits.min_speed_mps, limits.max_speed_mps, "m/s"),
        ("yaw_rate", labels.yaw_rate, -limits.max_abs_yaw_rate_rads, limits.max_abs_yaw_rate_rads, "rad/s"),
    ):
        v = np.asarray(values, dtype=np.float64)
        bad = np.flatnonzero(np.isfinite(v) & ((v < lo) | (v > hi)))
        if bad.size:
            k = int(bad[0])
            raise SourceError(
                f"{where}: transition frame {int(frames[k])} -> {int(frames[k + 1])}: "
                f"{name} {v[k]:.4g} {unit} ({labels.source}) is outside [{lo:g}, {hi:g}] {unit}; "
                f"{bad.size} such transitions. Wrong units in the ground truth?"
            )
    return labels


def clean_points(points: np.ndarray, *, where: str) -> tuple[np.ndarray, int]:
    """Float32 (N, >=3) points with non-finite rows dropped, and how many were dropped."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise SourceError(f"{where}: expected points of shape (N, >=3), got {pts.shape}")
    pts = pts.astype(np.float32, copy=False)
    if pts.flags.c_contiguous and np.isfinite(pts.reshape(-1)).all():
        return pts, 0  # the common case, checked on the contiguous buffer (row-wise is 10x slower)
    finite = np.isfinite(pts[:, :3]).all(axis=1)
    n_bad = int(pts.shape[0] - np.count_nonzero(finite))
    if n_bad:
        pts = pts[finite]
    return pts, n_bad


class Sequence(ABC):
    """One continuous recording of one sensor: frames in time order plus ground truth.

    The protocol every reader follows (build, predict and adapt use nothing else):

    - set by each reader: ``name``, ``path`` (file or folder read), ``format``, and the
      per-frame arrays ``times`` (float64 s, strictly increasing) and ``frame_numbers``
      (int64), and :meth:`read_points`;
    - optional, with defaults here: ``role`` (``train``/``test``), ``areas`` (one string
      per frame), ``sensor``, ``time_reference``, ``truth`` (False: opened scans only),
      ``truth_names``, ``sequential`` (True: frames decode in order, so a build reads the
      whole sequence in one task), ``times_file`` (the file the times come from, for
      messages) and ``stream`` (the :class:`~lidarodom.sources.streams.GroundTruthStream`
      the default :meth:`labels` averages; None when the labels come from elsewhere);
    - filled while listing: ``skipped`` (reason -> frames dropped) and ``warnings``
      (messages for the build summary).

    ``seq[i]`` is a :class:`Frame`; :meth:`labels` defaults to the mean of ``stream`` over
    each transition (NaN labels when opened scans only); a reader whose truth is not one
    stream (poses, two topics) overrides it.
    """

    name: str
    path: Path
    format: str
    times: np.ndarray
    frame_numbers: np.ndarray
    role: str = ""
    areas: np.ndarray | None = None
    time_reference: str = "end of sweep"
    sensor: str = ""  # a lidarodom.sensors name; '' when the source does not say
    truth: bool = True  # False: opened scans only, its ground truth never read (labels all NaN, source "none")
    # Names (fnmatch patterns) of files or folders in ``path`` that hold ground truth; a scans-only
    # sequence leaves them out of its fingerprint, so its key never depends on a file it never reads.
    truth_names: tuple[str, ...] = ()
    # True when reading frame i continues from frame i-1 (a pcap's decoder): restarting the
    # stream per chunk would be quadratic, so a build reads the whole sequence in one task.
    sequential: bool = False
    times_file: Path | None = None  # where the times were read, named by the scan-period check
    stream: GroundTruthStream | None = None  # the ground truth the default labels() averages

    def __init__(self) -> None:
        self.skipped: dict[str, int] = {}
        self.warnings: list[str] = []  # found while listing (e.g. ground truth shorter than the scans)

    def __len__(self) -> int:
        return len(self.times)

    def __getitem__(self, i: int) -> Frame:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"{self.name}: frame index {i} out of range for {n} frames")
        i %= n
        return Frame(self.read_points(i), float(self.times[i]), int(self.frame_numbers[i]))

    def describe(self, i: int) -> str:
        """``path, frame N`` for error messages."""
        return f"{self.frame_path(i)}, frame {int(self.frame_numbers[i])}"

    def frame_path(self, i: int) -> str:
        """The file that holds frame ``i`` (the recording itself unless one file per frame)."""
        return str(self.path)

    def tags(self) -> dict:
        """Provenance stored with the sequence (small, JSON-serialisable)."""
        return {
            "name": self.name,
            "path": str(self.path),
            "format": self.format,
            "role": self.role,
            "time_reference": self.time_reference,
            "sensor": self.sensor,
        }

    def fingerprint_files(self) -> list[Path]:
        """The files whose change means the stored sequence is stale (sizes and times are compared)."""
        root = Path(self.path)
        if not root.is_dir():
            files = [root]
        else:  # ground truth a scans-only sequence ignores is left out by name, before any stat
            files = sorted(f for f in root.rglob("*") if not self._is_truth_file(f.relative_to(root)) and f.is_file())
        extra = self.tags().get("label_source_file")
        if extra and Path(extra).is_file() and Path(extra) not in files:
            files.append(Path(extra))
        return files

    def _is_truth_file(self, relative: Path) -> bool:
        """Whether a file under ``path`` is ground truth that a scans-only sequence ignores (names, no stat)."""
        return not self.truth and any(fnmatch.fnmatch(part, pat) for part in relative.parts for pat in self.truth_names)

    def fingerprint(self) -> str:
        """A digest of the names, sizes and modification times of :meth:`fingerprint_files`."""
        import hashlib

        h = hashlib.sha1()
        for f in self.fingerprint_files():
            try:
                st = f.stat()
            except OSError:
                continue
            h.update(f"{f}|{st.st_size}|{st.st_mtime_ns}\n".encode())
        return h.hexdigest()[:16]

    @abstractmethod
    def read_points(self, i: int) -> np.ndarray:
        """Float32 (N, >=3) points of frame ``i`` (raw: may contain non-finite rows)."""

    def labels(self, kept: np.ndarray) -> TransitionLabels:
        """Ground truth of the transitions between consecutive frames ``kept`` (indices, increasing).

        The mean of ``stream`` over each transition; NaN (source ``none``) when opened scans only.
        """
        kept = np.asarray(kept, dtype=np.int64)
        if not self.truth:
            return no_labels(kept)
        if self.stream is None:
            raise SourceError(
                f"{self.path}: {type(self).__name__} has no ground-truth stream; a reader whose labels "
                "come from elsewhere overrides labels()"
            )
        return self.stream.labels_for(self.times[kept])

    def key_options(self) -> dict:
        """Options that change what is stored; part of the idempotency key."""
        return {}
