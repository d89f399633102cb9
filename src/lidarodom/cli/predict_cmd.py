"""``lidarodom predict``: the bundled (or any) model over a recording -> a CSV of estimates per scan."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lidarodom.cli.app import (
    CSV_SUFFIXES,
    FIGURE_SUFFIXES,
    FORCE_HELP,
    MCAP_SUFFIXES,
    OutputFile,
    app,
    check_outputs,
    console,
    fail,
)
from lidarodom.cli.ros_options import (
    FRAME_ID_OPTION,
    ODOM_FRAME_OPTION,
    ODOM_TOPIC_OPTION,
    SIGMA_SPEED_OPTION,
    SIGMA_YAW_OPTION,
    TWIST_TOPIC_OPTION,
    mcap_options,
    model_sigma,
)


@app.command("predict")
def predict_command(
    recording: Path = typer.Argument(..., help="A recording (KITTI, pcap, bag, PCD folder, simulator) or a store."),
    out: Path = typer.Option(Path("estimates.csv"), "--out", "-o", help="CSV: sequence,frame,t,speed_kmh,..."),
    model: str = typer.Option("default", "--model", "-m", help="'default' (bundled), a checkpoint .pt or an .onnx."),
    format: str = typer.Option("auto", "--format", help="Format of RECORDING (see `lidarodom build --help`)."),
    plot: Path = typer.Option(None, "--plot", help="Also draw speed and yaw rate over time (PNG, PDF or SVG)."),
    mirror: bool = typer.Option(False, help="Average each estimate with that of the mirrored pair."),
    filtered: bool = typer.Option(
        False, "--filter", help="Add speed_kmh_filtered, yaw_rate_degs_filtered: through the causal filter."
    ),
    smoothed: bool = typer.Option(
        False,
        "--smooth",
        help="Add speed_kmh_smoothed, yaw_rate_degs_smoothed: through the offline smoother (uses later scans).",
    ),
    row_check: bool = typer.Option(True, help="Refuse a sensor whose elevation band misses the model's rows."),
    any_sensor: bool = typer.Option(
        False, "--any-sensor", help="Estimate anyway when a single-sensor model meets another sensor's scans."
    ),
    scan_topic: str = typer.Option(None, help="ROS bag: the PointCloud2 or VelodyneScan topic (auto when unique)."),
    mcap: Path = typer.Option(
        None, "--mcap", help="Also write ROS 2 TwistWithCovarianceStamped + Odometry messages to this MCAP file."
    ),
    mcap_with_input: bool = typer.Option(
        False, "--mcap-with-input", help="ROS bag input: the MCAP holds the input bag's messages too."
    ),
    frame_id: str = FRAME_ID_OPTION,
    odom_frame: str = ODOM_FRAME_OPTION,
    twist_topic: str = TWIST_TOPIC_OPTION,
    odom_topic: str = ODOM_TOPIC_OPTION,
    sigma_speed_kmh: float = SIGMA_SPEED_OPTION,
    sigma_yaw_degs: float = SIGMA_YAW_OPTION,
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
) -> None:
    """Estimate speed and yaw rate for every scan of a recording with the bundled model (or --model).

    Example:

        lidarodom predict drive.pcap --out estimates.csv --plot estimates.png

        lidarodom predict ../shared/data/real/kitti_odom_mini --any-sensor --out kitti.csv   # VLP-16 model, HDL-64E

        lidarodom predict drive.pcap --out estimates.csv --filter

        lidarodom predict drive.pcap --out estimates.csv --smooth     # offline: each scan also from the next ones

        lidarodom predict drive.bag --mcap estimates.mcap --mcap-with-input --frame-id base_link
    """
    from lidarodom.inference import Predictor
    from lidarodom.inference.recording import predict_recording
    from lidarodom.models.checkpoint import CheckpointError

    check_outputs(
        OutputFile("--out", out, CSV_SUFFIXES, "estimates.csv"),
        OutputFile("--plot", plot, FIGURE_SUFFIXES, "estimates.png"),
        OutputFile("--mcap", mcap, MCAP_SUFFIXES, "estimates.mcap"),
        force=force,
    )
    mcap_opts = mcap_options(mcap, frame_id, odom_frame, twist_topic, odom_topic)
    if mcap_with_input:
        _check_bag_input(mcap, recording, format)
    try:
        predictor = Predictor.load(model, mirror=mirror)
    except (CheckpointError, FileNotFoundError, ValueError, ImportError) as exc:
        text = str(exc)  # the checkpoint's errors start with its file name already
        raise fail(f"--model {text}" if text.startswith(str(model)) else f"--model {model}: {text}") from None
    sigma = model_sigma(predictor, sigma_speed_kmh, sigma_yaw_degs, required=mcap is not None)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    try:
        with Progress(*columns, console=console) as progress:
            task = progress.add_task("reading", total=None)

            def on_sequence(name: str, n: int) -> None:
                progress.reset(task, total=n, description=f"sequence {name}")

            run = predict_recording(
                recording,
                predictor,
                fmt=format,
                source_options={"scan_topic": scan_topic},  # scans only: predict never reads the truth
                check_rows=row_check,
                on_sequence=on_sequence,
                on_frame=lambda: progress.advance(task),
                fallback_sigma=sigma,
                any_sensor=any_sensor,
            )
    except (ValueError, FileNotFoundError, OSError, ImportError) as exc:
        raise fail(str(exc)) from None
    if not run.rows:
        raise fail(f"{recording}: no estimate ({run.frames} frames read, {len(run.skipped)} unreadable or empty)")
    for flag, wanted, apply in (("--filter", filtered, run.apply_filter), ("--smooth", smoothed, run.apply_smoother)):
        try:
            if wanted:
                apply()
        except ValueError as exc:
            raise fail(f"{flag}: {exc}; give --sigma-speed-kmh and --sigma-yaw-degs") from None
    written: list[Path] = []
    try:
        _write_outputs(run, out, plot, mcap, sigma, recording if mcap_with_input else None, mcap_opts, written)
    except BaseException:
        for path in written:  # a failed command leaves nothing behind
            path.unlink(missing_ok=True)
        raise
    console.print(
        f"{len(run.rows):,} estimates from {run.frames:,} frames -> [bold]{out}[/]"
        + (f", plot [bold]{plot}[/]" if plot else "")
    )
    if run.skipped:
        console.print(f"[yellow]{len(run.skipped)} unreadable or empty frame(s) skipped[/], e.g. {run.skipped[0]}")
    for warning in run.warnings:
        console.print(f"[yellow]warning:[/] {escape(warning)}")


def _check_bag_input(mcap: Path | None, recording: Path, fmt: str) -> None:
    """--mcap-with-input needs --mcap and a ROS bag."""
    from lidarodom.sources import SourceError, guess_format

    if mcap is None:
        raise fail("--mcap-with-input needs --mcap FILE")
    try:
        kind = guess_format(recording) if fmt == "auto" else fmt
    except SourceError as exc:
        raise fail(str(exc)) from None
    if kind != "rosbag":
        raise fail(f"--mcap-with-input: {recording} is a {kind} recording, not a ROS bag; drop the flag")


def _write_outputs(run, out: Path, plot, mcap, sigma, input_bag, mcap_opts: dict, written: list[Path]) -> None:
    """The CSV, then the MCAP and the plot; ``written`` collects each file once it is complete."""
    run.write_csv(out)
    written.append(out)
    if mcap is not None:
        try:
            writer = run.write_mcap(mcap, sigma=sigma, input_bag=input_bag, **mcap_opts)
        except (ValueError, OSError, ImportError) as exc:
            raise fail(f"--mcap {mcap}: {exc}; nothing written") from None
        written.append(mcap)
        copied = f" and {writer.copied:,} input messages" if input_bag is not None else ""
        console.print(
            f"{writer.written:,} twist + odometry messages{copied} -> [bold]{mcap}[/] (sigma: "
            f"{', '.join(sorted(writer.sigma_sources)) or 'none'})"
        )
        if writer.flagged:
            console.print(
                f"[yellow]{len(writer.flagged)} estimate(s) not written to the MCAP[/] "
                f"(no finite sigma), e.g. {escape(writer.flagged[0])}"
            )
    if plot is not None:
        from lidarodom.evaluation.plots import plot_estimates
        from lidarodom.io_utils import save_figure

        try:
            written.append(save_figure(plot_estimates(run), plot))
        except (ValueError, OSError) as exc:
            raise fail(f"--plot {plot}: could not draw the plot ({exc}); nothing written") from None
