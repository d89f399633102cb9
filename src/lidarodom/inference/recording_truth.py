"""The ground truth of a recording next to ``predict``'s estimates, read apart from the scans.

``predict`` opens a recording scans only (``truth=False``): a KITTI folder without poses, a bag
without an odometry topic, must still be predicted.  Its truth is read here, separately, where the
format has it: :func:`read_recording_truth` opens the recording again with ``truth=True`` and takes
each sequence's ``labels()``: the labels ``build`` would store (the format's default label source,
e.g. a simulator's ``imu.csv`` where there is one, else the poses).  Where the truth is absent
(the reader says so with a :class:`~lidarodom.sources.SourceError`) there is none, and no error;
any other failure is no truth either, but it is logged as a warning and returned, so a command
shows it rather than hiding it.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RecordingTruth", "read_recording_truth"]

log = logging.getLogger(__name__)


@dataclass
class RecordingTruth:
    """Per sequence name: frame numbers (n,) and the truth (n, 2) in SI of the transition ending at
    each frame (row 0 NaN: the first scan has no transition); ``why_none``: why there is no truth at
    all ('' when there is some); ``warnings``: failures other than an absent truth."""

    sequences: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    why_none: str = ""
    warnings: list[str] = field(default_factory=list)

    def at(self, name: str, frames: np.ndarray) -> np.ndarray:
        """(len(frames), 2) SI truth of the transitions ending at ``frames`` of sequence ``name``; NaN where none."""
        out = np.full((len(frames), 2), np.nan)
        if name not in self.sequences:
            return out
        numbers, labels = self.sequences[name]
        order = np.argsort(numbers, kind="stable")
        pos = np.clip(np.searchsorted(numbers[order], frames), 0, len(numbers) - 1)
        found = numbers[order][pos] == np.asarray(frames)
        out[found] = labels[order][pos[found]]
        return out


def read_recording_truth(
    recording: str | os.PathLike, *, fmt: str = "auto", source_options: dict | None = None, selection=None
) -> RecordingTruth:
    """The truth of ``recording`` (anything ``open_source`` reads) for the scans ``selection`` keeps."""
    from lidarodom.sources import SourceError, open_source
    from lidarodom.sources.selection import select_sequences

    where = str(recording)
    try:
        sequences = select_sequences(open_source(recording, fmt, truth=True, **(source_options or {})), selection)
        found = {str(seq.name): _sequence_truth(seq) for seq in sequences}
    except SourceError as exc:  # the reader's word for "no ground truth here" (or none it can read)
        log.info("%s: no ground truth next to the estimates (%s)", where, exc)
        return RecordingTruth(why_none=str(exc))
    except (OSError, ValueError, ImportError, KeyError, IndexError) as exc:
        message = f"{where}: ground truth not read ({type(exc).__name__}: {exc}); the CSV has no truth columns"
        log.warning("%s", message)
        return RecordingTruth(why_none=message, warnings=[message])
    kept = {name: value for name, value in found.items() if np.isfinite(value[1]).any()}
    if not kept:
        log.info("%s: the ground truth covers no transition", where)
        return RecordingTruth(why_none=f"{where}: the ground truth covers no transition")
    return RecordingTruth(kept)


def _sequence_truth(seq) -> tuple[np.ndarray, np.ndarray]:
    n = len(seq)
    labels = seq.labels(np.arange(n, dtype=np.int64))
    truth = np.full((n, 2), np.nan)
    if n > 1:
        truth[1:, 0], truth[1:, 1] = labels.speed, labels.yaw_rate
    return np.asarray(seq.frame_numbers, dtype=np.int64), truth
