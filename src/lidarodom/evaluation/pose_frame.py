"""The recording's own pose frame of an evaluated sequence: where its ``.kitti`` trajectories go.

A KITTI odometry sequence has one: the poses of ``poses/NN.txt`` (cam0's, ``P_i``) and the
calibration ``Tr`` (``T_cam0_velo``) of its ``calib.txt``.  The store keeps where a sequence was
read from (its entry's ``path``, ``label_source_file``), so the evaluation reads both from
there (:class:`~lidarodom.sources.kitti.KittiOdometrySequence` with ``labels="poses"``).  Any
other source, or a KITTI folder that is no longer where the store says (or has no pose file or
no ``Tr``), has none: its trajectories stay in the vehicle frame (docs/evaluation.md).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

__all__ = ["recording_poses"]

log = logging.getLogger(__name__)
_VEHICLE = "its .kitti trajectories stay in the vehicle frame"


def recording_poses(store, table: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per evaluated sequence with a pose frame: (its poses at the trajectory's poses (n+1, 4, 4), ``Tr``).

    The trajectory's poses are those of the frame before its first transition, then of each
    transition's frame (``table["frame"]``), as ``_trajectory_metrics`` dead-reckons them.
    """
    out = {}
    by_label = {store.label(seq): seq for seq in store.sequences}
    for name in dict.fromkeys(table["sequence"].tolist()):
        seq = by_label.get(name)
        found = _pose_frame(seq, store.root) if seq is not None else None
        if found is None:
            continue
        poses, tr = found
        rows = np.flatnonzero(table["sequence"] == name)
        first = np.flatnonzero(np.asarray(seq.times) == table["t_from"][rows[0]])
        if first.size != 1:
            log.info("%s: the first transition's start is not one stored frame; %s", name, _VEHICLE)
            continue
        frames = np.concatenate([[int(seq.frames[first[0]])], table["frame"][rows].astype(np.int64)])
        if frames.max() >= len(poses):
            log.info("%s: %d poses, frame %d evaluated; %s", name, len(poses), frames.max(), _VEHICLE)
            continue
        out[name] = (poses[frames], tr)
    return out


def _pose_frame(seq, root: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(the recording's poses by frame number (M, 4, 4), ``Tr`` (4, 4)) of a stored KITTI sequence, else None."""
    entry = seq.entry
    if entry.get("format") != "kitti":
        return None
    from lidarodom.sources import SourceError
    from lidarodom.sources.kitti import KittiOdometrySequence

    folder = _located(entry.get("path", ""), root)
    pose_file = _located(entry.get("label_source_file", ""), root) if entry.get("label_source") == "poses" else None
    if folder is None:
        log.info("sequence %s: %s not found; %s", entry.get("name"), entry.get("path"), _VEHICLE)
        return None
    try:
        recording = KittiOdometrySequence(folder, labels="poses", poses=pose_file)
    except (SourceError, OSError, ValueError) as exc:
        log.info("sequence %s: no pose frame (%s); %s", entry.get("name"), exc, _VEHICLE)
        return None
    return recording.poses, recording.Tr


def _located(path: str, root: Path) -> Path | None:
    """``path`` as the store recorded it (relative to where it was built), else relative to the store's folder."""
    if not path:
        return None
    for candidate in (Path(path), Path(root).parent / path):
        if candidate.exists():
            return candidate
    return None
