"""``lidarodom simulate``: drive the procedural town and write a KITTI-layout dataset."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from lidarodom.cli.app import app, console, fail


@app.command()
def simulate(
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (KITTI Odometry layout inside)."),
    preset: str = typer.Option("demo", "--preset", "-p", help="tiny | demo | paper"),
    seed: int = typer.Option(0, "--seed", help="Random seed: same seed, same files."),
    sensor: str = typer.Option("vlp16", "--sensor", help="vlp16 | hdl64 (HDL-64E as on the KITTI car)"),
    pcap: bool = typer.Option(False, "--pcap", help="Also write velodyne.pcap per sequence (VLP-16 only)."),
    preview: bool = typer.Option(False, "--preview", help="Also write OUT/preview.png (map + one scan)."),
    no_distortion: bool = typer.Option(False, "--no-distortion", help="Fire the whole sweep from one pose."),
) -> None:
    """Simulate urban drives with a roof LiDAR and exact ground truth.

    Writes OUT/dataset/sequences/NN/{velodyne/*.bin, times.txt, calib.txt, imu.csv},
    OUT/dataset/poses/NN.txt and, last, OUT/manifest.json.  Sequence 00 is the
    training drive (area A), 01 the test drive (A, then the unseen area B).

    Example (about 100 frames, a few seconds):

        lidarodom simulate --preset tiny --out sim_tiny --seed 1 --preview
    """
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.writer import drive_summary

    try:
        config = make_preset(preset, seed=seed, sensor=sensor)
    except ValueError as exc:
        raise fail(str(exc))
    if no_distortion:
        config.lidar.motion_distortion = False
    if pcap and config.sensor not in ("vlp16", "vlp-16"):
        raise fail("--pcap writes VLP-16 packets; use --sensor vlp16")
    console.print(f"planning the town and the drives (preset [bold]{preset}[/], seed {seed}, {sensor}) ...")
    started = time.perf_counter()
    try:
        sim = Simulation(config)
    except (ValueError, RuntimeError) as exc:
        raise fail(f"could not set up the simulation: {exc}")
    _check_disk(sim, out, pcap)
    _write_with_progress(sim, out, pcap)
    elapsed = time.perf_counter() - started
    _print_summary(sim, [drive_summary(d) for d in sim.drives], elapsed)
    if preview:
        from lidarodom.sim.preview import write_preview

        write_preview(sim, out / "preview.png")
        console.print(f"preview: {out / 'preview.png'}")
    console.print(f"[green]done[/]: {out}  ({sim.n_frames} frames in {elapsed:.1f} s, "
                  f"{sim.n_frames / elapsed:.0f} frames/s)")


def _check_disk(sim, out: Path, pcap: bool) -> None:
    """Refuse to start a run that cannot fit (the paper preset's raw scans take ~17 GB)."""
    import shutil

    rays = sim.sensor.points_per_revolution
    need = sim.n_frames * rays * 16 * (1.6 if pcap else 1.0)  # float32 x4 per return (+ packets)
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    console.print(f"about {need / 1e9:.1f} GB of scans will be written ({free / 1e9:.0f} GB free)")
    if need > free:
        raise fail(f"{out}: needs about {need / 1e9:.1f} GB but only {free / 1e9:.1f} GB are free; "
                   "stream long drives into the dataset store instead (lidarodom.sim.iter_frames)")


def _write_with_progress(sim, out: Path, pcap: bool) -> None:
    from lidarodom.sim import write_kitti_dataset

    columns = (TextColumn("[bold]simulating"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]:.0f} frames/s"), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("frames", total=sim.n_frames, fps=0.0)
        t0 = time.perf_counter()

        def on_frame(_frame) -> None:
            progress.update(task, advance=1, fps=(progress.tasks[0].completed + 1) / (time.perf_counter() - t0))

        try:
            write_kitti_dataset(sim, out, pcap=pcap, on_frame=on_frame)
        except (OSError, ValueError) as exc:
            raise fail(f"could not write {out}: {exc}")


def _print_summary(sim, summaries: list[dict], elapsed: float) -> None:
    table = Table(title="simulated drives")
    for col in ("seq", "role", "frames", "areas", "km", "min", "speed km/h", "yaw rate deg/s"):
        table.add_column(col)
    for drive, s in zip(sim.drives, summaries):
        areas = ", ".join(f"{a}: {n}" for a, n in s["frames_per_area"].items())
        table.add_row(drive.config.sequence, drive.config.role, str(s["n_frames"]), areas,
                      f"{s['distance_km']:.2f}", f"{s['duration_s'] / 60:.1f}",
                      "{:.0f} .. {:.0f}".format(*s["speed_kmh_range"]),
                      "{:+.0f} .. {:+.0f}".format(*s["yaw_rate_degs_range"]))
    console.print(table)
    km = sum(s["distance_km"] for s in summaries)
    minutes = sum(s["duration_s"] for s in summaries) / 60
    console.print(f"total {km:.2f} km, {minutes:.1f} min of driving; {int(np.sum([s['n_frames'] for s in summaries]))} "
                  f"frames simulated in {elapsed:.1f} s")
