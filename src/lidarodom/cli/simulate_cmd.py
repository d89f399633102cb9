"""``lidarodom simulate``: drive the procedural town; write a KITTI-layout dataset or stream into a store."""

from __future__ import annotations

import time

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import build, options_from
from lidarodom.sim.request import SimRequest

COLUMNS = ("[bold]simulating", "bar", "m/n", "{task.fields[fps]:.0f} frames/s", "left")


@cli.app.command()
@options_from(SimRequest, short={"out": "-o", "preset": "-p"}, plain=("pcap", "no_distortion", "all_rays", "force"))
def simulate(
    preview: bool = typer.Option(False, "--preview", help="Also write preview.png (map + one scan)."),
    quiet: bool = cli.QUIET_OPTION,
    **options,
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
    from lidarodom.sim.request import check_request, planning_line, run_request, summary_lines

    request = build(SimRequest, **options)
    with cli.handle_errors():  # every refusal before the (slow) planning
        config, image_spec = check_request(request)
    cli.show(planning_line(request, config))
    started = time.perf_counter()
    with cli.handle_errors(RuntimeError, flag="could not set up the simulation:"):
        sim = Simulation(config)
    with (
        cli.handle_errors(flag=f"could not write {request.out}:" if request.out else ""),
        cli.progress_bar("frames", sim.n_frames, columns=COLUMNS, fps=0.0) as progress,
    ):
        t0 = time.perf_counter()  # the rate of the frames alone, the planning aside

        def on_frames(done: int) -> None:
            progress.update(progress.task_ids[0], completed=done, fps=done / max(time.perf_counter() - t0, 1e-9))

        where = run_request(sim, request, image_spec, on_frames=on_frames, note=cli.console.print)
    elapsed, picture = time.perf_counter() - started, (where / "preview.png" if preview else None)
    if picture:
        from lidarodom.sim.preview import write_preview

        write_preview(sim, picture)
    cli.show(*summary_lines(sim, elapsed, request.store or request.out, preview=picture))
