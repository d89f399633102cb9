"""The adapt teacher: labels for pairs of scans from KISS-ICP, run forward and backward.

A recording without ground truth still holds its motion: a scan matcher over the full scans
recovers it, offline and far more slowly than the network, which is what an offline teacher
may be.  :func:`teacher_poses` runs KISS-ICP (the baseline's own configuration,
:func:`lidarodom.evaluation.baselines.kiss_pipeline`) over the sequence twice, forward over
scans 0..n-1 and, with a fresh pipeline, backward over n-1..0.  The two passes share the scans
but not their history: each registration leans on the local map and the motion prior built
from the scans before it, so where the map or the prior misleads one pass the other, which
reaches the same pair from the other side, usually disagrees.

:func:`teacher_labels` turns the two pose chains into labels for every pair ``(j, i)`` with
``i - j`` in ``steps`` (the network's scan gaps).  The relative motion ``inv(P_j) @ P_i`` of
either pass (it does not depend on the pass's world frame) gives a speed
``|translation| / (t_i - t_j)`` and a yaw rate ``yaw / (t_i - t_j)`` (SI, positive = left);
the label is the mean of the two passes, the disagreement their absolute difference, and the
teacher's noise estimate ``sigma = disagreement / sqrt(2)``, floored.

The rules, checked in this order; a dropped pair carries the first that fails as its reason:

1. ``"non-finite"``: a pose the label uses is not finite.
2. ``"start-up of both passes"``: KISS-ICP's first registrations have no motion prior and a
   map of one or two scans.  The forward pass is cold on a pair that starts within its first
   ``start_up`` scans (``j < start_up``), the backward pass on one that ends within its first,
   the sequence's last ``start_up`` scans (``i >= n - start_up``).  Where one pass is cold the
   label is the other pass's alone, with the larger floor of a one-pass label as its sigma
   and no disagreement (NaN); only where both are cold (a pair spanning a short sequence, at
   most ``2 * start_up + k - 1`` scans long) is there nothing to trust.
3. ``"too few points"``: a scan of the pair kept fewer than ``min_points`` points after
   KISS-ICP's voxel downsampling in a pass the label uses (off unless asked for).
4. ``"forward/backward disagree"``: the passes' speeds or yaw rates differ by more than
   ``max_disagreement_mps`` / ``max_disagreement_rads``.
5. ``"beyond max displacement"``: the pair's displacement ``speed * dt`` exceeds
   ``max_displacement_m``, the network's envelope (beyond about 1.7 m between the scans it
   reads low): a right label the student cannot learn from.

What the disagreement cannot see: an error both passes share.  Both register the same
undeskewed scans, so where the yaw rate changes (into and out of turns) both lag alike; and
where the scene fixes no motion along the road (a structure-poor road whose ground rings look
the same from scan to scan) both lock to zero motion together and agree.  The floor on sigma
stands for the first; nothing here detects the second (``min_points`` may, for a known sensor).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from lidarodom.evaluation.baselines import kiss_pipeline
from lidarodom.geometry import invert_transforms, yaw_of
from lidarodom.labels import check_times

__all__ = [
    "BOTH_COLD",
    "DISAGREE",
    "NON_FINITE",
    "REASONS",
    "TOO_FAR",
    "TOO_FEW_POINTS",
    "TeacherLabels",
    "TeacherRun",
    "teacher_labels",
    "teacher_poses",
]

log = logging.getLogger(__name__)

NON_FINITE = "non-finite"
BOTH_COLD = "start-up of both passes"
TOO_FEW_POINTS = "too few points"
DISAGREE = "forward/backward disagree"
TOO_FAR = "beyond max displacement"
REASONS = (NON_FINITE, BOTH_COLD, TOO_FEW_POINTS, DISAGREE, TOO_FAR)  # in the order the rules are checked

# The floor of sigma [m/s, rad/s].  A single |forward - backward| is a one-sample estimate,
# and most of the teacher's error is common to both passes (the same undeskewed scans: a lag
# where the yaw rate changes, at the entry and exit of turns), which no disagreement shows.
# The floor is that common error's size, so sigma sits at the floor for most pairs and only
# the disagreement's tail raises it.  A rate, not a pose error: the measured error did not
# shrink with the pair's gap k.  Measured on simulated VLP-16 town drives and KITTI 01/02/04/05.
SIGMA_FLOOR_MPS = 0.25
SIGMA_FLOOR_RADS = float(np.radians(0.5))
# A one-pass label (the other pass cold) has no second opinion to flag a failure: a wider floor.
# Its measured error was no larger than a two-pass label's, hence a modest factor.
COLD_SIGMA_FLOOR_MPS = 1.5 * SIGMA_FLOOR_MPS
COLD_SIGMA_FLOOR_RADS = 1.5 * SIGMA_FLOOR_RADS

# Defaults for the disagreement rule: just above the largest disagreement of normal pairs on the
# simulated drives and KITTI 01/02/04/05 (below it, dropping gained no accuracy), below that of
# failed registrations (frames lost mid-turn).
MAX_DISAGREEMENT_MPS = 1.0
MAX_DISAGREEMENT_RADS = float(np.radians(1.0))


@dataclass(frozen=True)
class TeacherRun:
    """The poses of both KISS-ICP passes over one sequence of ``n`` scans.

    ``forward[i]`` and ``backward[i]`` are scan i's pose (4x4) in each pass's own world frame
    (its first scan's); ``forward_points[i]`` / ``backward_points[i]`` how many points of scan i
    KISS-ICP registered (after its voxel downsampling); ``ms_per_scan`` the mean registration
    time over both passes.
    """

    forward: np.ndarray  # (n, 4, 4)
    backward: np.ndarray  # (n, 4, 4)
    forward_points: np.ndarray  # (n,) int64
    backward_points: np.ndarray  # (n,) int64
    ms_per_scan: float

    def __post_init__(self) -> None:
        n = len(self.forward) if np.ndim(self.forward) == 3 else -1
        for name in ("forward", "backward"):
            shape = np.shape(getattr(self, name))
            if len(shape) != 3 or shape[1:] != (4, 4) or shape[0] != n:
                raise ValueError(f"TeacherRun.{name}: expected poses of shape (n, 4, 4) with n={n}, got {shape}")
        for name in ("forward_points", "backward_points"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(
                    f"TeacherRun.{name}: expected ({n},) point counts, got {np.shape(getattr(self, name))}"
                )

    @property
    def n_scans(self) -> int:
        return len(self.forward)


@dataclass(frozen=True)
class TeacherLabels:
    """The teacher's label for each pair of scans (``earlier`` < ``later``), all arrays of length P.

    ``speed`` [m/s] and ``yaw_rate`` [rad/s] are SI over the pair's own ``dt`` [s]; the
    disagreements are |forward - backward| (NaN where one pass alone gives the label);
    ``sigma_*`` the teacher's noise estimate; ``keep`` whether the pair passed every rule and
    ``reason`` why not (``""`` when kept, else one of :data:`REASONS`).
    """

    earlier: np.ndarray
    later: np.ndarray
    dt: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    disagreement_speed: np.ndarray
    disagreement_yaw: np.ndarray
    sigma_speed: np.ndarray
    sigma_yaw: np.ndarray
    keep: np.ndarray
    reason: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.earlier)
        for f in fields(self):
            if np.shape(getattr(self, f.name)) != n or len(n) != 1:
                raise ValueError(
                    f"TeacherLabels.{f.name}: expected shape {n} like earlier, got {np.shape(getattr(self, f.name))}"
                )

    def __len__(self) -> int:
        return len(self.earlier)

    @property
    def step(self) -> np.ndarray:
        """The scan gap ``later - earlier`` of each pair."""
        return self.later - self.earlier

    def counts(self) -> dict[str, int]:
        """How many pairs each rule dropped, ``{reason: number}``, in rule order (rules that dropped none left out)."""
        return {r: int(np.sum(self.reason == r)) for r in REASONS if np.any(self.reason == r)}

    def kept(self) -> TeacherLabels:
        """The kept pairs only."""
        keep = np.asarray(self.keep, bool)
        return TeacherLabels(**{f.name: np.asarray(getattr(self, f.name))[keep] for f in fields(self)})


def _scan_points(scan: np.ndarray, index: int) -> np.ndarray:
    pts = np.asarray(scan)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"scan {index}: expected points of shape (N, >=3), got {pts.shape}")
    pts = pts[:, :3].astype(np.float64)
    return np.ascontiguousarray(pts[np.all(np.isfinite(pts), axis=1)])  # as the baseline drops them


def _one_pass(read_scan, order, n, max_range, min_range, on_scan) -> tuple[np.ndarray, np.ndarray, float]:
    """Register the scans in ``order`` with a fresh pipeline: (poses (n,4,4), points kept (n,), seconds)."""
    icp = kiss_pipeline(max_range, min_range)
    poses, kept, elapsed = np.full((n, 4, 4), np.nan), np.zeros(n, np.int64), 0.0
    for i in order:
        pts = _scan_points(read_scan(i), i)
        start = time.perf_counter()
        _, source = icp.register_frame(pts, np.zeros(len(pts)))
        elapsed += time.perf_counter() - start
        poses[i], kept[i] = icp.last_pose, len(source)
        if on_scan is not None:
            on_scan()
    return poses, kept, elapsed


def teacher_poses(
    read_scan: Callable[[int], np.ndarray],
    n_scans: int,
    *,
    max_range: float = 100.0,
    min_range: float = 1.0,
    on_scan: Callable[[], None] | None = None,
) -> TeacherRun:
    """Run KISS-ICP forward over scans 0..n-1, then a fresh pipeline backward over n-1..0.

    ``read_scan(i)`` returns scan i as (N, >=3) points in the sensor frame; it is called twice
    per scan (once a pass) so a long drive of large scans never sits in memory.  ``on_scan`` is
    called after each registration (2n times), for a progress bar.
    """
    n = int(n_scans)
    if n != n_scans or n < 2:
        raise ValueError(f"n_scans: need a whole number of at least 2 scans, got {n_scans!r}")
    fwd, fwd_pts, t_fwd = _one_pass(read_scan, range(n), n, max_range, min_range, on_scan)
    bwd, bwd_pts, t_bwd = _one_pass(read_scan, range(n - 1, -1, -1), n, max_range, min_range, on_scan)
    ms = 1e3 * (t_fwd + t_bwd) / (2 * n)
    log.info("teacher: %d scans forward and backward, %.1f ms per registration", n, ms)
    return TeacherRun(fwd, bwd, fwd_pts, bwd_pts, ms)


def _pairs(n: int, steps: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    ks = [int(k) for k in steps]
    if not ks or any(k != s or k < 1 for k, s in zip(ks, steps)) or len(set(ks)) != len(ks):
        raise ValueError(f"steps: expected distinct positive whole scan gaps, got {list(steps)!r}")
    earlier = np.concatenate([np.arange(n - k, dtype=np.int64) for k in ks if k < n] or [np.zeros(0, np.int64)])
    later = np.concatenate([np.arange(k, n, dtype=np.int64) for k in ks if k < n] or [np.zeros(0, np.int64)])
    return earlier, later


def _motion(poses: np.ndarray, j: np.ndarray, i: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed and yaw rate of each pair from one pass's poses (NaN poses give NaN)."""
    P = np.asarray(poses, np.float64)
    with np.errstate(invalid="ignore"):
        D = invert_transforms(P[j]) @ P[i]
        return np.linalg.norm(D[:, :3, 3], axis=1) / dt, yaw_of(D) / dt


def _check_options(counts: dict[str, int], thresholds: dict[str, float]) -> None:
    for name, value in counts.items():
        if int(value) != value or value < 0:
            raise ValueError(f"{name}: expected a whole number >= 0, got {value!r}")
    for name, value in thresholds.items():
        if not value > 0:
            raise ValueError(f"{name}: expected a positive number, got {value!r}")


def _combine(f: np.ndarray, b: np.ndarray, use_f: np.ndarray, use_b: np.ndarray):
    """(label, disagreement) of one quantity: the mean where both passes count, else the one that does."""
    label = np.where(use_f & use_b, 0.5 * (f + b), np.where(use_f, f, b))
    with np.errstate(invalid="ignore"):
        disagreement = np.where(use_f & use_b, np.abs(f - b), np.nan)
    return label, disagreement


def _sigma(disagreement: np.ndarray, floor: float, cold_floor: float) -> np.ndarray:
    # |f - b| of two passes with errors of spread s each has spread s * sqrt(2): the division
    # gives one pass's spread, kept for the mean because the passes' errors are partly shared.
    with np.errstate(invalid="ignore"):
        return np.where(np.isnan(disagreement), cold_floor, np.fmax(disagreement / np.sqrt(2.0), floor))


def _points_used(run: TeacherRun, j: np.ndarray, i: np.ndarray, use_f: np.ndarray, use_b: np.ndarray) -> np.ndarray:
    """The fewest points KISS-ICP registered of either scan of each pair, in the passes its label uses."""
    none = np.iinfo(np.int64).max
    fp, bp = np.asarray(run.forward_points), np.asarray(run.backward_points)
    return np.minimum(np.where(use_f, np.minimum(fp[j], fp[i]), none), np.where(use_b, np.minimum(bp[j], bp[i]), none))


def _first_failed(failed: list[np.ndarray]) -> np.ndarray:
    """(P,) reasons: the first of :data:`REASONS` whose mask (in the same order) is set, else ""."""
    reason = np.full(len(failed[0]), "", dtype=f"<U{max(map(len, REASONS))}")
    for name, mask in zip(reversed(REASONS), reversed(failed)):  # later rules first, so the first wins
        reason[mask] = name
    return reason


def teacher_labels(
    run: TeacherRun,
    times: np.ndarray,
    *,
    steps: Sequence[int] = (1, 2, 3),
    max_displacement_m: float = 1.7,
    max_disagreement_mps: float = MAX_DISAGREEMENT_MPS,
    max_disagreement_rads: float = MAX_DISAGREEMENT_RADS,
    start_up: int = 2,
    min_points: int = 0,
) -> TeacherLabels:
    """Labels, noise estimates and keep/drop decisions for every pair ``i - j`` in ``steps``.

    ``times`` (n,) are the scan times [s]; ``min_points`` (0: off) drops pairs with a scan of
    fewer registered points.  See the module docstring for the rules.
    """
    n = run.n_scans
    t = check_times(times)
    if t.shape != (n,):
        raise ValueError(f"times: expected {n} scan times (one per scan of the run), got {t.shape[0]}")
    _check_options(
        {"start_up": start_up, "min_points": min_points},
        {
            "max_displacement_m": max_displacement_m,
            "max_disagreement_mps": max_disagreement_mps,
            "max_disagreement_rads": max_disagreement_rads,
        },
    )
    j, i = _pairs(n, steps)
    dt = t[i] - t[j]
    v_f, w_f = _motion(run.forward, j, i, dt)
    v_b, w_b = _motion(run.backward, j, i, dt)
    cold_f, cold_b = j < start_up, i >= n - start_up
    use_f, use_b = ~cold_f | cold_b, ~cold_b | cold_f  # both cold: both count, and the pair is dropped
    speed, d_speed = _combine(v_f, v_b, use_f, use_b)
    yaw_rate, d_yaw = _combine(w_f, w_b, use_f, use_b)
    sigma_speed = _sigma(d_speed, SIGMA_FLOOR_MPS, COLD_SIGMA_FLOOR_MPS)
    sigma_yaw = _sigma(d_yaw, SIGMA_FLOOR_RADS, COLD_SIGMA_FLOOR_RADS)
    with np.errstate(invalid="ignore"):  # NaN (no second opinion, a lost pose) fails no comparison
        reason = _first_failed(
            [
                ~(np.isfinite(speed) & np.isfinite(yaw_rate)),
                cold_f & cold_b,
                _points_used(run, j, i, use_f, use_b) < min_points,
                (d_speed > max_disagreement_mps) | (d_yaw > max_disagreement_rads),
                speed * dt > max_displacement_m,
            ]
        )
    return TeacherLabels(
        earlier=j,
        later=i,
        dt=dt,
        speed=speed,
        yaw_rate=yaw_rate,
        disagreement_speed=d_speed,
        disagreement_yaw=d_yaw,
        sigma_speed=sigma_speed,
        sigma_yaw=sigma_yaw,
        keep=reason == "",
        reason=reason,
    )
