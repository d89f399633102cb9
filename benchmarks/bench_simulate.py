"""Simulator throughput: frames/s end to end (ray casting, sensor model, traffic, writing).

Run as ``python benchmarks/bench_simulate.py [--frames N] [--only sensors|demo]
[--demo-frames N] [--before SRC]``; prints markdown tables.

- ``sensors``: a VLP-16 and an HDL-64E drive in the default town, rendered and
  written as KITTI ``.bin`` files.  Reference, in the same run on the same rays: the
  bare Embree cast of the static town (what no simulator can avoid), and for the
  VLP-16 also trimesh's own first-hit query (``mesh.ray.intersects_first``).
- ``demo``: the ``demo`` preset (its drives cut to ``--demo-frames`` frames each; 0:
  whole) three ways: in KITTI layout as the demo writes it, streamed into a store
  casting every ray, and streamed casting only the rays the data image can use (the
  ``simulate --store`` default).  Reference, in the same run: the bare Embree cast of
  the same rays (every ray; and the image rays alone).  ``--before SRC`` runs the
  same measurement with the lidarodom package at ``SRC`` (an older checkout's
  ``src``) in a subprocess first, for a before/after table from one command.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lidarodom.sensors import get_sensor
from lidarodom.sim import DriveConfig, SimConfig, Simulation, make_preset, write_kitti_dataset
from lidarodom.sim.lidar import column_layout, laser_azimuth_offsets
from lidarodom.sources.kitti import write_kitti_bin


def _rays_of(sim: Simulation, frame: int, drive_index: int = 0):
    """The world-frame rays of one frame (without distortion, which does not change the cost)."""
    sensor = sim.sensor
    drive = sim.drives[drive_index]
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


def _frame_rays(sim: Simulation, i: int, k: int):
    """(origins, directions, image-ray indices or None) of the rays ``render(i, k)`` casts."""
    if not hasattr(sim, "rays"):  # a lidarodom from before Simulation.rays: the undistorted rays
        o, d = _rays_of(sim, k, i)
        return o, d, None
    from lidarodom.image import get_spec
    from lidarodom.sim.image_rays import ImageRays

    r = sim.rays(i, k)
    mask = ImageRays(get_spec("paper"))(r.azimuth_rad, r.elevation_rad, r.vertical_offset_m)
    return r.origins, r.directions, np.flatnonzero(mask)


def _bare_cast(sim: Simulation) -> tuple[float, float | None]:
    """ms/frame of the bare Embree cast of every frame's rays (all of them; the image rays alone)."""
    total = image = 0.0
    max_range = sim.sensor.max_range_m
    for i, drive in enumerate(sim.drives):
        for k in range(drive.config.n_frames):
            o, d, idx = _frame_rays(sim, i, k)
            t0 = time.perf_counter()
            sim._static.cast(o, d, max_range)
            total += time.perf_counter() - t0
            if idx is not None:
                o, d = o[idx], d[idx]  # the gather is part of the masked path's cost, not of Embree's
                t0 = time.perf_counter()
                sim._static.cast(o, d, max_range)
                image += time.perf_counter() - t0
    n = sim.n_frames
    return 1e3 * total / n, (1e3 * image / n if hasattr(sim, "rays") else None)


def bench_demo(frames_per_drive: int) -> dict:
    """ms/frame of the demo preset: KITTI layout, store (all rays), store (image rays), bare casts."""
    from lidarodom.sim.to_store import stream_to_store

    config = make_preset("demo", seed=0)
    if frames_per_drive:
        config.drives = [d.model_copy(update={"n_frames": frames_per_drive}) for d in config.drives]
    t0 = time.perf_counter()
    sim = Simulation(config)
    row = {"setup_s": time.perf_counter() - t0, "frames": sim.n_frames, "rays": len(_frame_rays(sim, 0, 0)[0])}
    from lidarodom.data.build import build_store  # noqa: F401 - imported before the clock starts
    from lidarodom.image import make_image

    make_image(sim.render(0, 0).points)  # warm-up: numba caches of the sweep and the image, page faults
    n = sim.n_frames
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_kitti_dataset(sim, Path(tmp) / "kitti")
        row["kitti_ms"] = 1e3 * (time.perf_counter() - t0) / n
        has_rays = "rays" in inspect.signature(stream_to_store).parameters
        for rays in ("all", "image") if has_rays else ("all",):
            t0 = time.perf_counter()
            stream_to_store(sim, Path(tmp) / f"store_{rays}", **({"rays": rays} if has_rays else {}))
            row[f"store_{rays}_ms"] = 1e3 * (time.perf_counter() - t0) / n
    row["cast_ms"], row["cast_image_ms"] = _bare_cast(sim)
    row["image_rays"] = len(_frame_rays(sim, 0, 0)[2]) if has_rays else None
    return row


def _before(src: str, frames_per_drive: int) -> dict:
    env = {**os.environ, "PYTHONPATH": src}
    cmd = [sys.executable, __file__, "--only", "demo", "--demo-frames", str(frames_per_drive), "--json"]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _print_demo(rows: list[tuple[str, dict]]) -> None:
    print(
        "| code | frames | path | ms/frame | frames/s | bare Embree cast, all rays, ms/frame | "
        "end to end / cast | bare cast of the image rays ms/frame |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    paths = (("kitti_ms", "KITTI layout (the demo)"), ("store_all_ms", "store, all rays"))
    paths += (("store_image_ms", "store, image rays"),)
    for label, r in rows:
        for key, name in paths:
            if key not in r:
                continue
            img = f"{r['cast_image_ms']:.2f}" if r.get("cast_image_ms") else "-"
            print(
                f"| {label} | {r['frames']} | {name} | {r[key]:.2f} | {1e3 / r[key]:.1f} | {r['cast_ms']:.2f} | "
                f"{r[key] / r['cast_ms']:.2f} | {img} |"
            )
    r = rows[-1][1]
    if r.get("image_rays"):
        print(f"\nRays per scan: {r['rays']:,}; cast for the paper image: {r['image_rays']:,}.")
    print(f"Setup (town + drive planning + traffic): {r['setup_s']:.1f} s.")


def _print_sensors(rows: list[dict]) -> None:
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
    print(f"\nSetup (town + drive planning + traffic): {rows[0]['setup_s']:.1f} s.\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=200, help="sensors: VLP-16 frames (HDL-64E: a fifth)")
    parser.add_argument("--no-trimesh", action="store_true", help="sensors: skip the trimesh reference")
    parser.add_argument("--only", choices=("sensors", "demo"), help="run one of the two benchmarks")
    parser.add_argument("--demo-frames", type=int, default=400, help="demo: frames per drive (0: the whole preset)")
    parser.add_argument("--before", metavar="SRC", help="demo: also measure the lidarodom package at SRC")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # for --before's subprocess
    args = parser.parse_args()
    if args.json:
        print(json.dumps(bench_demo(args.demo_frames)))
        return
    print(f"Simulator benchmark ({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs)\n")
    if args.only != "demo":
        rows = [bench("vlp16", args.frames, not args.no_trimesh), bench("hdl64e", max(args.frames // 5, 5), False)]
        print(f"Town of {rows[0]['triangles']:,} triangles.\n")
        _print_sensors(rows)
    if args.only != "sensors":
        demo = [("before", _before(args.before, args.demo_frames))] if args.before else []
        demo.append(("this", bench_demo(args.demo_frames)))
        _print_demo(demo)


if __name__ == "__main__":
    main()
