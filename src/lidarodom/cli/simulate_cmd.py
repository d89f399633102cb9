"""``lidarodom simulate``: drive the procedural town; write a KITTI-layout dataset or stream into a store."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

from lidarodom.cli.app import QUIET_OPTION, app, console, handle_errors, progress_bar, summary_table

COLUMNS = (
    TextColumn("[bold]simulating"),
    BarColumn(),
    MofNCompleteColumn(),
    TextColumn("{task.fields[fps]:.0f} frames/s"),
    TimeRemainingColumn(),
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
    from lidarodom.sim.request import DRIVE_HEADERS, SimRequest, check_request, drive_table, run_request

    options = dict(locals())  # the parameters, named as SimRequest's fields
    request = SimRequest(**{f.name: options[f.name] for f in dataclasses.fields(SimRequest)})
    with handle_errors():  # every refusal before the (slow) planning
        config, image_spec = check_request(request)
    console.print(
        f"planning the town and the drives (preset [bold]{preset}[/], seed {seed}, {sensor or config.sensor}) ..."
    )
    started = time.perf_counter()
    with handle_errors(RuntimeError, flag="could not set up the simulation:"):
        sim = Simulation(config)
    with (
        handle_errors(flag=f"could not write {out}:" if out else ""),
        progress_bar("frames", sim.n_frames, columns=COLUMNS, fps=0.0) as progress,
    ):
        t0 = time.perf_counter()  # the rate of the frames alone, the planning aside

        def on_frames(done: int) -> None:
            progress.update(progress.task_ids[0], completed=done, fps=done / max(time.perf_counter() - t0, 1e-9))

        where = run_request(sim, request, image_spec, on_frames=on_frames, note=console.print)
    elapsed = time.perf_counter() - started
    rows, totals = drive_table(sim, elapsed)
    console.print(summary_table("simulated drives", DRIVE_HEADERS, rows))
    console.print(totals)
    if preview:
        from lidarodom.sim.preview import write_preview

        write_preview(sim, where / "preview.png")
        console.print(f"preview: {where / 'preview.png'}")
    rate = f"{sim.n_frames} frames in {elapsed:.1f} s, {sim.n_frames / elapsed:.0f} frames/s"
    console.print(f"[green]done[/]: {store or out}  ({rate})")
