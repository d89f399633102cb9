"""Simulator throughput: frames/s end to end (ray casting, sensor model, traffic, .bin writing).

Run as ``python benchmarks/bench_simulate.py [--frames N]``; prints a markdown
table.  The reference, measured in the same run on the same rays, is the bare
Embree cast of the static town (what no simulator can avoid), and for the
VLP-16 also trimesh's own first-hit query (``mesh.ray.intersects_first``) on
the same mesh and rays.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from lidarodom.sensors import get_sensor
from lidarodom.sim import DriveConfig, SimConfig, Simulation
from lidarodom.sim.lidar import column_layout, laser_azimuth_offsets
from lidarodom.sources.kitti import write_kitti_bin


def _rays_of(sim: Simulation, frame: int):
    """The world-frame rays of one frame (without distortion, which does not change the cost)."""
    sensor = sim.sensor
    drive = sim.drives[0]
    az, _ = column_layout(sensor, sim.config.lidar, float(drive.frame_times[frame]), np.random.default_rng(0))
    az = az[:, None] - laser_azimuth_offsets(sensor)[None, :]
    el = sensor.elevations_rad()[None, :]
    T = drive.T_world_lidar[frame]
    yaw = np.arctan2(T[1, 0], T[0, 0])
    d = np.stack(
        [np.cos(el) * np.cos(az + yaw), np.cos(el) * np.sin(az + yaw), np.broadcast_to(np.sin(el), az.shape)], axis=-1
    ).reshape(-1, 3)
    o = np.broadcast_to(T[:3, 3], d.shape)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def bench(sensor_name: str, n_frames: int, with_trimesh: bool) -> dict:
    config = SimConfig(seed=1, sensor=sensor_name, drives=[DriveConfig(n_frames=n_frames + 20, skip_s=30.0)])
    t0 = time.perf_counter()
    sim = Simulation(config)
    setup = time.perf_counter() - t0
    frames = range(10, 10 + n_frames)
    with tempfile.TemporaryDirectory() as tmp:
        sim.render(0, 0)  # warm-up
        t0 = time.perf_counter()
        n_points = 0
        for k in frames:
            f = sim.render(0, k)
            write_kitti_bin(Path(tmp) / f"{k:06d}.bin", f.points)
            n_points += len(f.points)
        e2e = (time.perf_counter() - t0) / n_frames
    rays = [_rays_of(sim, k) for k in frames]
    max_range = get_sensor(sensor_name).max_range_m
    t0 = time.perf_counter()
    for o, d in rays:
        sim._static.cast(o, d, max_range)
    cast = (time.perf_counter() - t0) / n_frames
    row = {
        "sensor": sim.sensor.name,
        "frames": n_frames,
        "rays": len(rays[0][0]),
        "points": n_points // n_frames,
        "fps": 1.0 / e2e,
        "e2e_ms": 1e3 * e2e,
        "cast_ms": 1e3 * cast,
        "setup_s": setup,
        "triangles": sim.world.n_triangles,
        "trimesh_ms": None,
    }
    if with_trimesh:
        import trimesh

        mesh = trimesh.Trimesh(sim.world.vertices, sim.world.faces, process=False)
        engine = mesh.ray  # trimesh's own query (its Embree back end when embreex is installed)
        o, d = rays[0]
        engine.intersects_first(o[:10], d[:10])  # builds its scene
        t0 = time.perf_counter()
        for o, d in rays[:20]:
            engine.intersects_first(o, d)
        row["trimesh_ms"] = 1e3 * (time.perf_counter() - t0) / 20
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=200, help="VLP-16 frames (HDL-64E: a fifth)")
    parser.add_argument("--no-trimesh", action="store_true", help="skip the trimesh reference")
    args = parser.parse_args()
    rows = [bench("vlp16", args.frames, not args.no_trimesh), bench("hdl64e", max(args.frames // 5, 5), False)]
    print(
        f"Simulator benchmark ({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"town of {rows[0]['triangles']:,} triangles)\n"
    )
    print(
        "| sensor | frames | rays/scan | points/scan | end to end frames/s | ms/frame | Embree cast ms/frame "
        "| end to end / cast | plain trimesh ms/scan |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        tm = f"{r['trimesh_ms']:.0f}" if r["trimesh_ms"] else "-"
        print(
            f"| {r['sensor']} | {r['frames']} | {r['rays']:,} | {r['points']:,} | {r['fps']:.1f} | "
            f"{r['e2e_ms']:.1f} | {r['cast_ms']:.1f} | {r['e2e_ms'] / r['cast_ms']:.2f} | {tm} |"
        )
    print(f"\nSetup (town + drive planning + traffic): {rows[0]['setup_s']:.1f} s.")


if __name__ == "__main__":
    main()
