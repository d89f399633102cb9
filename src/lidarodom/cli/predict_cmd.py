"""``lidarodom predict``: the bundled (or any) model over a recording -> a CSV of estimates per scan."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import typer
from rich.markup import escape

from lidarodom.cli.app import (
    CSV_SUFFIXES,
    FIGURE_SUFFIXES,
    FORCE_OPTION,
    MCAP_SUFFIXES,
    QUIET_OPTION,
    STDOUT,
    OutputFile,
    app,
    check_outputs,
    console,
    fail,
    handle_errors,
    open_data_output,
    progress_bar,
    set_output_mode,
    warn,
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
from lidarodom.cli.selection_options import JUMP_OPTION, N_SCANS_OPTION, SEQUENCE_OPTION, selection_from_options


@app.command("predict")
def predict_command(
    recording: Path = typer.Argument(..., help="A recording (KITTI, pcap, bag, PCD folder, simulator) or a store."),
    out: Path = typer.Option(
        Path("estimates.csv"), "--out", "-o", help="CSV: sequence,frame,t,speed_kmh,... ('-': to stdout)."
    ),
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
    sequence: str = SEQUENCE_OPTION,
    n_scans: int = N_SCANS_OPTION,
    jump: int = JUMP_OPTION,
    quiet: bool = QUIET_OPTION,
    force: bool = FORCE_OPTION,
) -> None:
    """Estimate speed and yaw rate for every scan of a recording with the bundled model (or --model).

    Example:

        lidarodom predict drive.pcap --out estimates.csv --plot estimates.png

        lidarodom predict ../shared/data/real/kitti_odom_mini --any-sensor --out kitti.csv   # VLP-16 model, HDL-64E

        lidarodom predict drive.pcap --out estimates.csv --filter

        lidarodom predict drive.pcap --out estimates.csv --smooth     # offline: each scan also from the next ones

        lidarodom predict drive.bag --mcap estimates.mcap --mcap-with-input --frame-id base_link

        lidarodom predict kitti_root --sequence 07 --jump 100 --n-scans 50 --out - | head   # CSV on stdout

    Where the recording has ground truth (poses, a ground-truth topic ...), the CSV also holds
    speed_kmh_true and yaw_rate_degs_true, and the plot draws it.
    """
    from lidarodom.inference.recording import predict_recording

    to_stdout = str(out) == STDOUT
    set_output_mode(quiet=quiet, data_on_stdout=to_stdout)
    check_outputs(
        OutputFile("--out", None if to_stdout else out, CSV_SUFFIXES, "estimates.csv"),
        OutputFile("--plot", plot, FIGURE_SUFFIXES, "estimates.png"),
        OutputFile("--mcap", mcap, MCAP_SUFFIXES, "estimates.mcap"),
        force=force,
    )
    mcap_opts = mcap_options(mcap, frame_id, odom_frame, twist_topic, odom_topic)
    if mcap_with_input:
        _check_bag_input(mcap, recording, format)
    selection = selection_from_options(sequence, n_scans, jump)
    predictor = _load_predictor(model, mirror)
    sigma = model_sigma(predictor, sigma_speed_kmh, sigma_yaw_degs, required=mcap is not None)
    with handle_errors(), progress_bar("reading") as progress:
        task = progress.task_ids[0]
        run = predict_recording(
            recording,
            predictor,
            fmt=format,
            source_options={"scan_topic": scan_topic},
            check_rows=row_check,
            on_sequence=lambda name, n: progress.reset(task, total=n, description=f"sequence {name}"),
            on_frame=lambda: progress.advance(task),
            fallback_sigma=sigma,
            any_sensor=any_sensor,
            selection=selection,
        )
    if not run.rows:
        raise fail(f"{recording}: no estimate ({run.frames} frames read, {len(run.skipped)} unreadable or empty)")
    with handle_errors():
        run.apply(filtered=filtered, smoothed=smoothed)
    _write_outputs(run, open_data_output(out), plot, mcap, sigma, recording if mcap_with_input else None, mcap_opts)
    _summarise(run, "stdout" if to_stdout else out, plot)


def _load_predictor(model: str, mirror: bool):
    """The model of ``--model``; a clear one-line error naming the flag when it cannot be loaded."""
    from lidarodom.inference import Predictor
    from lidarodom.models.checkpoint import CheckpointError

    try:
        return Predictor.load(model, mirror=mirror)
    except (CheckpointError, FileNotFoundError, ValueError, ImportError) as exc:
        text = str(exc)  # the checkpoint's errors start with its file name already
        raise fail(f"--model {text}" if text.startswith(str(model)) else f"--model {model}: {text}") from None


def _summarise(run, out, plot: Path | None) -> None:
    """What was written and what to read the estimates with (on stderr when the CSV is on stdout)."""
    truth = " with the ground truth" if run.truth is not None else ""
    console.print(
        f"{len(run.rows):,} estimates from {run.frames:,} frames{truth} -> [bold]{out}[/]"
        + (f", plot [bold]{plot}[/]" if plot else "")
    )
    if run.truth is None and run.why_no_truth:  # a recording without truth is fine: said, not warned
        console.print(f"no ground truth columns: {escape(run.why_no_truth)}", soft_wrap=True)
    if run.skipped:
        console.print(f"[yellow]{len(run.skipped)} unreadable or empty frame(s) skipped[/], e.g. {run.skipped[0]}")
    for warning in run.warnings:
        warn(warning)


def _check_bag_input(mcap: Path | None, recording: Path, fmt: str) -> None:
    """--mcap-with-input needs --mcap and a ROS bag."""
    from lidarodom.sources import guess_format

    if mcap is None:
        raise fail("--mcap-with-input needs --mcap FILE")
    with handle_errors():
        kind = guess_format(recording) if fmt == "auto" else fmt
    if kind != "rosbag":
        raise fail(f"--mcap-with-input: {recording} is a {kind} recording, not a ROS bag; drop the flag")


def _write_outputs(run, out, plot, mcap, sigma, input_bag, mcap_opts: dict) -> None:
    """The MCAP and the plot, then the CSV (a path, or stdout last: a failure leaves no half output);
    a failed command removes the files it wrote."""
    written: list[Path] = []
    try:
        if mcap is not None:
            written.append(_write_mcap(run, mcap, sigma, input_bag, mcap_opts))
        if plot is not None:
            from lidarodom.evaluation.plots import write_estimates_plot

            with handle_errors(flag=f"--plot {plot}: could not draw the plot:"):
                written.append(write_estimates_plot(run, plot))
        _write_csv(run, out)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise


def _write_csv(run, out) -> None:
    """The CSV to its file, or to stdout; a reader that stops early (``| head``) is no error."""
    try:
        run.write_csv(out)
        if out is sys.stdout:
            out.flush()
    except BrokenPipeError:
        with contextlib.suppress(OSError, ValueError, AttributeError):  # no fileno: a test's captured stream
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit


def _write_mcap(run, mcap: Path, sigma, input_bag, mcap_opts: dict) -> Path:
    with handle_errors(flag=f"--mcap {mcap}:"):
        writer = run.write_mcap(mcap, sigma=sigma, input_bag=input_bag, **mcap_opts)
    copied = f" and {writer.copied:,} input messages" if input_bag is not None else ""
    sources = ", ".join(sorted(writer.sigma_sources)) or "none"
    console.print(f"{writer.written:,} twist + odometry messages{copied} -> [bold]{mcap}[/] (sigma: {sources})")
    if writer.flagged:
        console.print(
            f"[yellow]{len(writer.flagged)} estimate(s) not written to the MCAP[/] "
            f"(no finite sigma), e.g. {escape(writer.flagged[0])}"
        )
    return mcap
