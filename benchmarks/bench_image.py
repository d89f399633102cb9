"""Benchmark: make_image median time per scan on one core, against the plain numpy version.

    python benchmarks/bench_image.py            # prints a markdown table

The reference (lidarodom.image._reference: np.minimum.at + per-row np.interp,
float64) is timed in the same run, so the ratio holds on a noisy machine.
Scans: a synthetic VLP-16 revolution (28,800 points against a street of
walls, parked cars and ground) and real HDL-64E scans from kitti_odom_mini
(skipped when ../shared is absent).
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np

from lidarodom.image import make_image
from lidarodom.image._reference import make_image_reference
from lidarodom.sensors import VLP16
from lidarodom.sources.kitti import read_kitti_bin

KITTI_MINI = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "kitti_odom_mini"


def synthetic_vlp16_scan(seed: int = 0) -> np.ndarray:
    """One VLP-16 revolution (16 x 1800 rays) in a street: facades at 6-12 m, ground at -1.8 m."""
    rng = np.random.default_rng(seed)
    az = np.radians(np.arange(0.0, 360.0, VLP16.azimuth_resolution_deg) + rng.uniform(0, 0.2))
    el = VLP16.elevations_rad()
    A, E = np.meshgrid(az, el)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    wall = np.where(d[:, 1] > 0, 6.0 + 3 * (np.sin(np.arange(len(d)) / 700) > 0), 8.0)
    t_wall = wall / np.maximum(np.abs(d[:, 1]), 1e-9)
    t_ground = np.where(d[:, 2] < 0, VLP16.mount_height_m / np.maximum(-d[:, 2], 1e-9), np.inf)
    t = np.minimum(np.minimum(t_wall, t_ground), 100.0) + rng.normal(0, 0.03, len(d))
    pts = d * t[:, None]
    return np.hstack([pts, rng.uniform(0, 1, (len(d), 1))]).astype(np.float32)


def median_ms(fn, scan, repeats: int) -> float:
    fn(scan)  # warm-up (numba compilation or cache load)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(scan)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, as the issue asks
    scans = {"VLP-16 synthetic (28,800 pts)": synthetic_vlp16_scan()}
    if KITTI_MINI.is_dir():
        for seq in ("00", "05", "07"):
            path = KITTI_MINI / "dataset" / "sequences" / seq / "velodyne" / "000000.bin"
            if path.exists():
                pts = read_kitti_bin(path)
                scans[f"HDL-64E KITTI {seq}/000000 ({len(pts):,} pts)"] = pts
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, pinned to 1 core")
    print("| scan | make_image median ms | numpy reference median ms | speed-up |")
    print("|---|---|---|---|")
    for name, scan in scans.items():
        fast = median_ms(lambda s: make_image(s), scan, 200)
        ref = median_ms(lambda s: make_image_reference(s), scan, 20)
        print(f"| {name} | {fast:.3f} | {ref:.2f} | {ref / fast:.1f}x |")


if __name__ == "__main__":
    main()
