"""``lidarodom simulate``: drive the procedural town; write a KITTI-layout dataset or stream into a store."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

from lidarodom.cli.app import (
    QUIET_OPTION,
    app,
    console,
    fail,
    handle_errors,
    progress_bar,
    set_output_mode,
    summary_table,
)


@app.command()
def simulate(
    out: Path = typer.Option(None, "--out", "-o", help="Output folder (KITTI Odometry layout inside)."),
    store: Path = typer.Option(
        None,
        "--store",
        help="Stream the frames straight into this dataset store instead (no scans on disk; created or appended to).",
    ),
    preset: str = typer.Option("demo", "--preset", "-p", help="tiny | demo | paper | wide | scenes | envelope"),
    seed: int = typer.Option(0, "--seed", help="Random seed: same seed, same files."),
    sensor: str = typer.Option(
        None,
        "--sensor",
        help="Every drive's sensor: vlp16 (default) | puck-hires | vlp32c | hdl32e | hdl64e (as on the KITTI car) | "
        "os1-64 | os1-128.  Preset wide: default one per drive (test drives: os1-128).",
    ),
    pcap: bool = typer.Option(False, "--pcap", help="Also write velodyne.pcap per sequence (VLP-16 only)."),
    preview: bool = typer.Option(False, "--preview", help="Also write preview.png (map + one scan)."),
    no_distortion: bool = typer.Option(False, "--no-distortion", help="Fire the whole sweep from one pose."),
    spec: str = typer.Option("paper", "--spec", help="--store: image spec name (see `lidarodom image --help`)."),
    image_dtype: str = typer.Option("float16", "--image-dtype", help="--store: float16 | float32 | uint8."),
    labels: str = typer.Option(
        "imu", "--labels", help="--store: imu (measured, as `lidarodom build` takes imu.csv) | imu-true."
    ),
    all_rays: bool = typer.Option(
        False,
        "--all-rays",
        help="--store: cast every ray, not only those the data image can use (same images, about 1.6x slower).",
    ),
    force: bool = typer.Option(
        False, "--force", help="--out only: write into a folder that is not a simulation (--store never overwrites)."
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Simulate urban drives with a roof LiDAR and exact ground truth.

    With --out: writes OUT/dataset/sequences/NN/{velodyne/*.bin, times.txt, calib.txt, imu.csv},
    OUT/dataset/poses/NN.txt and, last, OUT/manifest.json.  With --store: the same drives go straight
    into the dataset store, as `lidarodom build` of the --out folder would store them, with the side
    files (no scans) under STORE/simulations/; only the rays the data image can use are cast (the images
    are those of whole scans, bit for bit; --all-rays casts them all).  Sequence 00 is the training
    drive (area A), 01 the test drive (A, then the unseen area B).  Preset wide: drives 00-07 train,
    08-09 validate (role val), 10-11 test, over the town, highway, rural roads, fields, a car park, a
    suburb and a tree-lined avenue, each with its own sensor and mount.  Preset scenes: four training
    drives on kinds of road a town has none of (a suburb, fields, a rural road, a car park) at town
    speeds.  Preset envelope: 27 drives (21 train, 6 val) over highways, roads and the town, 0-150
    km/h, each scanned at 5, 10 or 20 Hz (13,250 frames; --pcap refuses its 20 Hz drives).

    Examples (tiny: about 100 frames, a few seconds; paper: 40,756 frames, ~200 MB;
    wide: 5,700 frames, a few minutes):

        lidarodom simulate --preset tiny --out sim_tiny --seed 1 --preview

        lidarodom simulate --preset paper --store paper.store

        lidarodom simulate --preset wide --store wide.store

        lidarodom simulate --preset wide --sensor hdl64e --store wide_hdl64.store
    """
    from lidarodom.sim import Simulation
    from lidarodom.sim.writer import drive_summary

    set_output_mode(quiet=quiet, data_on_stdout=False)
    _check_flags(out, store, pcap, force)
    with handle_errors():
        config = _config(preset, seed, sensor, no_distortion=no_distortion, pcap=pcap)
        if out is not None:  # before the (slow) planning: a real dataset is never overwritten
            from lidarodom.sim.writer import check_sim_folder

            check_sim_folder(out, force=force)
        else:  # before the planning too: a store that cannot take these images is refused at once
            image_spec = _store_target(store, spec, image_dtype)
    console.print(
        f"planning the town and the drives (preset [bold]{preset}[/], seed {seed}, {sensor or config.sensor}) ..."
    )
    started = time.perf_counter()
    with handle_errors(RuntimeError, flag="could not set up the simulation:"):
        sim = Simulation(config)
    if store is not None:
        where = _stream_with_progress(sim, store, image_spec, image_dtype, labels, "all" if all_rays else "image")
    else:
        _write_with_progress(sim, out, pcap, force)
        where = out
    elapsed = time.perf_counter() - started
    _print_summary(sim, [drive_summary(d) for d in sim.drives], elapsed)
    if preview:
        from lidarodom.sim.preview import write_preview

        write_preview(sim, where / "preview.png")
        console.print(f"preview: {where / 'preview.png'}")
    console.print(
        f"[green]done[/]: {store or out}  ({sim.n_frames} frames in {elapsed:.1f} s, "
        f"{sim.n_frames / elapsed:.0f} frames/s)"
    )


def _check_flags(out: Path | None, store: Path | None, pcap: bool, force: bool) -> None:
    """The combinations of flags that cannot go together."""
    if (out is None) == (store is None):
        raise fail("give exactly one of --out (KITTI layout) or --store (stream into a dataset store)")
    if store is not None and pcap:
        raise fail("--pcap writes the scans as packets; it needs --out, not --store")
    if store is not None and force:
        raise fail("--force applies to --out only; --store appends to a store and never overwrites: leave --force out")


def _config(preset: str, seed: int, sensor: str | None, *, no_distortion: bool, pcap: bool):
    """The preset's configuration with the flags applied; --pcap's drives checked before the planning."""
    from lidarodom.sensors import get_sensor
    from lidarodom.sim import make_preset
    from lidarodom.sim.lidar import sensor_at_rate
    from lidarodom.sim.pcap import check_pcap_rate

    config = make_preset(preset, seed=seed, sensor=sensor)
    if no_distortion:
        config.lidar.motion_distortion = False
    if pcap:  # VLP-16 drives whose revolutions fill whole packets (5 or 10 Hz)
        if config.sensor not in ("vlp16", "vlp-16"):
            raise fail("--pcap writes VLP-16 packets; use --sensor vlp16")
        for d in config.drives:
            check_pcap_rate(sensor_at_rate(get_sensor(config.sensor), d.rotation_hz), f"sequence {d.sequence}")
    return config


def _progress(total: int):
    columns = (
        TextColumn("[bold]simulating"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]:.0f} frames/s"),
        TimeRemainingColumn(),
    )
    return progress_bar("frames", total, columns=columns, fps=0.0)


def _store_target(store: Path, spec_name: str, image_dtype: str):
    """The image spec for --store, once the store is known to take its images (every refusal, nothing written)."""
    from lidarodom.data.store import IMAGE_DTYPES
    from lidarodom.image import get_spec
    from lidarodom.sim.to_store import check_store

    if image_dtype not in IMAGE_DTYPES:
        raise fail(f"--image-dtype {image_dtype}: unknown; use one of {', '.join(IMAGE_DTYPES)}")
    with handle_errors(flag="--spec:"):
        image_spec = get_spec(spec_name)
    check_store(store, spec=image_spec, image_dtype=image_dtype)
    return image_spec


def _stream_with_progress(sim, store: Path, image_spec, image_dtype: str, labels: str, rays: str) -> Path:
    """Stream into the store with a progress bar; returns the side-file folder."""
    from lidarodom.sim.disk import store_disk_need
    from lidarodom.sim.to_store import stream_to_store

    with handle_errors():
        need = store_disk_need(sim, store, spec=image_spec, image_dtype=image_dtype)
        console.print(need.describe())
        need.check()
    offset = {d.config.sequence: sum(e.config.n_frames for e in sim.drives[:k]) for k, d in enumerate(sim.drives)}
    with handle_errors(), _progress(sim.n_frames) as progress:  # the message names the store or the file
        task, t0 = progress.task_ids[0], time.perf_counter()

        def on_progress(name: str, done: int, _total: int) -> None:
            completed = offset[name] + done
            progress.update(task, completed=completed, fps=completed / max(time.perf_counter() - t0, 1e-9))

        folder, reports = stream_to_store(
            sim, store, spec=image_spec, image_dtype=image_dtype, labels=labels, rays=rays, on_progress=on_progress
        )
    for r in reports:
        skipped = ", ".join(f"{n} {why}" for why, n in sorted(r.skipped.items())) or "none skipped"
        built = f", {r.stored} frames, {r.pairs} pairs, labels {r.label_source}, {skipped}"
        console.print(f"sequence {r.name}: {r.status}" + (built if r.status == "built" else ""))
    console.print(f"store {store}; side files (times, poses, imu.csv, manifest; no scans) in {folder}")
    return folder


def _write_with_progress(sim, out: Path, pcap: bool, force: bool = False) -> None:
    from lidarodom.sim import write_kitti_dataset
    from lidarodom.sim.disk import kitti_disk_need

    with handle_errors():  # refuse to start a run that cannot fit (the paper preset's scans take ~17 GB)
        need = kitti_disk_need(sim, out, pcap=pcap)
        console.print(need.describe())
        need.check()
    with handle_errors(flag=f"could not write {out}:"), _progress(sim.n_frames) as progress:
        task, t0 = progress.task_ids[0], time.perf_counter()

        def on_frame(_frame) -> None:
            progress.update(task, advance=1, fps=(progress.tasks[0].completed + 1) / (time.perf_counter() - t0))

        write_kitti_dataset(sim, out, pcap=pcap, on_frame=on_frame, force=force)


def _print_summary(sim, summaries: list[dict], elapsed: float) -> None:
    # units without brackets: "yaw rate deg/s" wraps in an 80-column terminal where "[deg/s]" would be cut
    headers = ("seq", "role", "scene", "sensor", "frames", "areas", "km", "min", "speed km/h", "yaw rate deg/s")
    table = summary_table("simulated drives", headers)
    for drive, s in zip(sim.drives, summaries):
        rate = "" if drive.config.rotation_hz is None else f" {drive.sensor.rotation_hz:g} Hz"
        table.add_row(
            drive.config.sequence,
            drive.config.role,
            drive.scene,
            drive.sensor.name + rate,
            str(s["n_frames"]),
            ", ".join(f"{a}: {n}" for a, n in s["frames_per_area"].items()),
            f"{s['distance_km']:.2f}",
            f"{s['duration_s'] / 60:.1f}",
            "{:.0f} .. {:.0f}".format(*s["speed_kmh_range"]),
            "{:+.0f} .. {:+.0f}".format(*s["yaw_rate_degs_range"]),
        )
    console.print(table)
    km, minutes = sum(s["distance_km"] for s in summaries), sum(s["duration_s"] for s in summaries) / 60
    frames = sum(s["n_frames"] for s in summaries)
    console.print(f"total {km:.2f} km, {minutes:.1f} min of driving; {frames} frames simulated in {elapsed:.1f} s")
