"""Adaptation pairs from the teacher's labels: (t, t-k) pairs, the held-out tail, and why pairs are dropped.

A pair (t, t-k) is the network's input of scans k apart, labelled with the motion between
them: a recording at 40 km/h so also shows the model 80 and 120 km/h, up to the envelope
(``max_displacement_m``).  The last ``holdout_fraction`` of each sequence's time is held
out: its pairs validate the fit and calibrate the sigma, and a pair that straddles the
boundary is dropped, so that no held-out scan is trained on.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from lidarodom.adapt.recordings import MIN_FORWARD_INFORMATION, RecordingData
from lidarodom.image import make_pair
from lidarodom.labels import nominal_period

__all__ = ["PairSet", "make_pairs"]

GAP_FACTOR = 1.5  # a pair k scans apart that spans more than (k - 1 + 1.5) periods crosses a lost scan


@dataclass
class PairSet:
    """Labelled pairs of several recordings; arrays of length P."""

    x: np.ndarray  # (P, 2, H, W) float32, channel 0 = t, 1 = t-k
    y: np.ndarray  # (P, 2) SI: mean speed [m/s], yaw rate [rad/s] over the pair
    dt: np.ndarray  # (P,) s between the two scans
    teacher_sigma: np.ndarray  # (P, 2) SI: the teacher's own noise
    recording: np.ndarray  # (P,) int: index into the recordings
    step: np.ndarray  # (P,) int: k
    t: np.ndarray  # (P,) s: time of the later scan
    holdout: np.ndarray  # (P,) bool
    dropped: list[Counter] = field(default_factory=list)  # per recording: reason -> one-scan pairs dropped
    usable: list[int] = field(default_factory=list)  # per recording: one-scan pairs kept (train + held out)

    def select(self, mask: np.ndarray) -> PairSet:
        m = np.asarray(mask, bool)
        keep = ("x", "y", "dt", "teacher_sigma", "recording", "step", "t", "holdout")
        return PairSet(**{k: getattr(self, k)[m] for k in keep}, dropped=self.dropped, usable=self.usable)

    def __len__(self) -> int:
        return len(self.y)


def _extra_reasons(data: RecordingData, labels, holdout_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(P,) reasons beyond the teacher's ("" = none) and (P,) held-out flags, for the teacher's pairs."""
    t = data.times
    period = nominal_period(t)
    reasons = np.full(len(labels.earlier), "", dtype=object)
    gap = (t[labels.later] - t[labels.earlier]) > (labels.later - labels.earlier - 1 + GAP_FACTOR) * period
    reasons[gap] = "spans a lost scan"
    # a pair (t, t-k) is as well pinned as the worst of the one-scan pairs it spans
    info = np.array([data.forward_information[j:i].min() for j, i in zip(labels.earlier, labels.later)])
    reasons[(info < MIN_FORWARD_INFORMATION) & (reasons == "")] = "forward motion unobservable"
    boundary = t[0] + (1.0 - holdout_fraction) * (t[-1] - t[0])
    holdout = t[labels.earlier] >= boundary
    straddles = (t[labels.earlier] < boundary) & (t[labels.later] >= boundary)
    reasons[straddles & (reasons == "")] = "straddles the held-out tail"
    return reasons, holdout


def make_pairs(
    recordings: list[RecordingData], *, steps: list[int], max_displacement_m: float, holdout_fraction: float
) -> PairSet:
    """The kept pairs of every recording (teacher labels), with the one-scan pairs' drop counts."""
    from lidarodom.adapt.teacher import teacher_labels

    parts, dropped, usable = [], [], []
    for r, data in enumerate(recordings):
        labels = teacher_labels(data.teacher_run(), data.times, steps=steps, max_displacement_m=max_displacement_m)
        extra, holdout = _extra_reasons(data, labels, holdout_fraction)
        reason = np.where(labels.reason != "", labels.reason, extra).astype(str)
        keep = reason == ""
        one = (labels.later - labels.earlier) == 1
        dropped.append(Counter(reason[one & ~keep].tolist()))
        usable.append(int(np.count_nonzero(one & keep)))
        k = np.flatnonzero(keep)
        later, earlier = labels.later[k], labels.earlier[k]
        x = np.stack([make_pair(data.images[i], data.images[j]) for i, j in zip(later, earlier)]) if len(k) else None
        parts.append(
            dict(
                x=x if x is not None else np.zeros((0, 2, *data.images.shape[1:]), np.float32),
                y=np.stack([labels.speed[k], labels.yaw_rate[k]], axis=1),
                dt=labels.dt[k],
                teacher_sigma=np.stack([labels.sigma_speed[k], labels.sigma_yaw[k]], axis=1),
                recording=np.full(len(k), r, np.int64),
                step=(later - earlier).astype(np.int64),
                t=data.times[later],
                holdout=holdout[k],
            )
        )
    merged = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]} if parts else {}
    return PairSet(**merged, dropped=dropped, usable=usable)


#: The teacher "stands still" while the initial model reads motion: below this share of the model's
#: speed, with the model above MIN_MOVING_MPS.  KISS-ICP's failure on scenes that do not pin the
#: forward motion is to lock near zero (both passes alike); a real standstill is read near zero by
#: the model too.  A teacher faster than the model (the real suburban drive of the feasibility note:
#: 38-49 km/h read as 21-44) is never dropped by this rule.
LOCKED_RATIO = 0.25
MIN_MOVING_MPS = 10.0 / 3.6


def drop_locked_teacher(pairs: PairSet, student_speed: np.ndarray) -> PairSet:
    """``pairs`` without those where the teacher reads a standstill and the initial model motion."""
    student = np.asarray(student_speed, np.float64)
    if student.shape != (len(pairs),):
        raise ValueError(f"student_speed: expected ({len(pairs)},), got {student.shape}")
    locked = (student > MIN_MOVING_MPS) & (pairs.y[:, 0] < LOCKED_RATIO * student)
    dropped = [Counter(c) for c in pairs.dropped]
    usable = list(pairs.usable)
    for r in np.unique(pairs.recording[locked & (pairs.step == 1)]):
        n = int(np.count_nonzero(locked & (pairs.step == 1) & (pairs.recording == r)))
        dropped[r]["teacher locked near zero"] += n
        usable[r] -= n
    out = pairs.select(~locked)
    out.dropped, out.usable = dropped, usable
    return out
