"""Readers for LiDAR recordings, one module per format, behind one registry.

``open_source(path, format="auto", **opts)`` returns a list of
:class:`~lidarodom.sources.base.Sequence`; ``guess_format(path)`` names the format
from the path alone; ``open_sources(paths, format, options)`` opens several, each with the
options its format takes.  Optional dependencies are imported only by their reader.

``truth=False`` opens every format scans only: no ground-truth file is opened (nor a bag's
ground-truth topic read), labels are NaN with source ``none``, and the options of
:data:`TRUTH_OPTIONS` are refused rather than silently ignored.  For commands that never
use labels (``predict``, ``adapt``), so they also read recordings that have none.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from lidarodom.sources.base import Frame, LabelLimits, Sequence, SourceError, TransitionLabels
from lidarodom.sources.open_many import open_sources

__all__ = [
    "FORMATS",
    "TRUTH_OPTIONS",
    "guess_format",
    "open_source",
    "open_sources",
    "Frame",
    "Sequence",
    "SourceError",
    "TransitionLabels",
    "LabelLimits",
]

# format -> (module, opener function, options it takes)
FORMATS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "kitti": ("lidarodom.sources.kitti", "open_kitti", ("labels", "sequences", "poses")),
    "kitti-raw": ("lidarodom.sources.kitti_raw", "open_kitti_raw", ("time",)),
    "pcap": ("lidarodom.sources.pcap", "open_pcap", ("gt", "model", "clock", "gt_time_offset_s")),
    "rosbag": ("lidarodom.sources.rosbag", "open_rosbag", ("scan_topic", "gt_topic", "yaw_topic", "model")),
    "pcd": ("lidarodom.sources.pcd", "open_pcd", ("times", "gt")),
    "sim": ("lidarodom.sim.to_store", "open_sim", ("labels", "sequences")),  # re-simulates a streamed store's scans
}
# format -> its options that only select ground truth: given (not None, not the default) with
# truth=False they are a SourceError naming them (the readers check; listed here for commands)
TRUTH_OPTIONS: dict[str, tuple[str, ...]] = {
    "kitti": ("labels", "poses"),
    "kitti-raw": (),
    "pcap": ("gt", "gt_time_offset_s"),
    "rosbag": ("gt_topic", "yaw_topic"),
    "pcd": ("gt",),
    "sim": ("labels",),
}


def guess_format(path: str | os.PathLike) -> str:
    """The format of a recording from its name and layout; raises SourceError when unknown."""
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file or folder")
    if p.is_file():
        by_suffix = {
            ".pcap": "pcap",
            ".pcapng": "pcap",
            ".bag": "rosbag",
            ".db3": "rosbag",
            ".mcap": "rosbag",
            ".pcd": "pcd",
        }
        if p.suffix.lower() in by_suffix:
            return by_suffix[p.suffix.lower()]
        raise SourceError(f"{p}: unknown recording type {p.suffix!r}; pass --format")
    if (p / "metadata.yaml").is_file():
        return "rosbag"
    if (p / "velodyne_points").is_dir() or any((d / "velodyne_points").is_dir() for d in _subdirs(p)):
        return "kitti-raw"
    if (
        (p / "velodyne").is_dir()
        or (p / "sequences").is_dir()
        or (p / "dataset" / "sequences").is_dir()
        or any((d / "velodyne").is_dir() for d in _subdirs(p))
    ):
        return "kitti"
    if any(p.glob("*.pcd")) or any(any(d.glob("*.pcd")) for d in _subdirs(p)):
        return "pcd"
    raise SourceError(
        f"{p}: cannot tell the format (no velodyne/, velodyne_points/, *.pcd, metadata.yaml); pass --format"
    )


def _subdirs(p: Path) -> list[Path]:
    return [d for d in p.iterdir() if d.is_dir()]


def open_source(path: str | os.PathLike, format: str = "auto", *, truth: bool = True, **opts) -> list[Sequence]:
    """Open a recording as a list of sequences; ``opts`` are the format's options (None = default).

    ``truth=False``: scans only, the ground truth never opened (module docstring).
    """
    fmt = guess_format(path) if format == "auto" else format
    if fmt not in FORMATS:
        raise SourceError(f"unknown format {fmt!r}; known: auto, {', '.join(FORMATS)}")
    module, opener, allowed = FORMATS[fmt]
    given = {k: v for k, v in opts.items() if v is not None}
    unknown = set(given) - set(allowed)
    if unknown:
        raise SourceError(
            f"{path}: option(s) {sorted(unknown)} do not apply to format {fmt!r} (it takes {list(allowed)})"
        )
    return getattr(importlib.import_module(module), opener)(path, truth=truth, **given)
