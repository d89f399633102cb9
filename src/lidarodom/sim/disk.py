"""How much disk a simulation will write, and a refusal before it starts when that does not fit.

The paper preset's raw scans take about 17 GB in the KITTI layout; streamed into a store the same
drives take about 200 MB.  Both estimates are made from the planned drives, before any frame is
rendered, so a run that cannot fit fails at once instead of after an hour with a full disk.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.errors import LidarodomError

__all__ = ["DiskNeed", "DiskSpaceError", "free_bytes", "kitti_disk_need", "store_disk_need"]

SCAN_BYTES_PER_RETURN = 16  # float32 x, y, z, intensity in a KITTI .bin
PCAP_FACTOR = 1.6  # the packets of --pcap on top of the .bin scans
IMU_ROW_BYTES = 50  # one row of imu.csv, about


class DiskSpaceError(LidarodomError, OSError):
    """A simulation would write more than the disk has free; the message names the folder."""


@dataclass(frozen=True)
class DiskNeed:
    """An estimate of the bytes a run will write into ``path`` beside the bytes free there."""

    path: Path
    need: int
    free: int
    into_store: bool

    def describe(self) -> str:
        """One line for a person: what will be written, and what is free."""
        if self.into_store:
            return f"about {self.need / 1e6:.0f} MB will be written into the store ({self.free / 1e9:.0f} GB free)"
        return f"about {self.need / 1e9:.1f} GB of scans will be written ({self.free / 1e9:.0f} GB free)"

    def check(self) -> None:
        """Raise :class:`DiskSpaceError` when the run cannot fit."""
        if self.need <= self.free:
            return
        if self.into_store:
            raise DiskSpaceError(
                f"{self.path}: needs about {self.need / 1e6:.0f} MB but only {self.free / 1e6:.0f} MB are free"
            )
        raise DiskSpaceError(
            f"{self.path}: needs about {self.need / 1e9:.1f} GB but only {self.free / 1e9:.1f} GB are free; "
            "stream long drives into the dataset store instead (--store STORE)"
        )


def free_bytes(path: str | os.PathLike) -> int:
    """Bytes free on the file system that ``path`` (or its nearest existing parent) is on."""
    probe = Path(path)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return shutil.disk_usage(probe).free


def store_disk_need(sim, store: str | os.PathLike, *, spec, image_dtype: str) -> DiskNeed:
    """What streaming ``sim`` into ``store`` writes: one image per frame and the drives' imu.csv."""
    per_image = int(np.prod(spec.shape)) * np.dtype(image_dtype).itemsize
    imu_rows = sum(d.instruments.t.size for d in sim.drives)
    need = sim.n_frames * per_image + imu_rows * IMU_ROW_BYTES
    return DiskNeed(Path(store), int(need), free_bytes(store), into_store=True)


def kitti_disk_need(sim, out: str | os.PathLike, *, pcap: bool) -> DiskNeed:
    """What writing ``sim`` in the KITTI layout into ``out`` writes: every return of every scan (+ packets)."""
    returns = sum(d.config.n_frames * d.sensor.points_per_revolution for d in sim.drives)
    need = returns * SCAN_BYTES_PER_RETURN * (PCAP_FACTOR if pcap else 1.0)
    return DiskNeed(Path(out), int(need), free_bytes(out), into_store=False)
