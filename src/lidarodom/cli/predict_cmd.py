"""``lidarodom predict``: the bundled (or any) model over a recording -> a CSV of estimates per scan."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

import lidarodom.cli.options as opt
import lidarodom.cli.ros_options as ros
from lidarodom.cli.app import (
    CSV_SUFFIXES,
    FIGURE_SUFFIXES,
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
from lidarodom.cli.model_options import build, options_from
from lidarodom.inference.predict_options import PredictOptions

_FLAGS = {"filtered": "--filter", "smoothed": "--smooth"}  # the fields whose flag is not --kebab-case of the name
PLAIN = ("any_sensor", "mcap_with_input", "force")  # flags without a --no- form


@app.command("predict")
@opt.PART_OPTIONS
@ros.ROS_OPTIONS
@options_from(PredictOptions, flags=_FLAGS, short={"out": "-o", "model": "-m"}, plain=PLAIN)
def predict_command(
    recording: Path = typer.Argument(..., help="A recording (KITTI, pcap, bag, PCD folder, simulator) or a store."),
    quiet: bool = QUIET_OPTION,
    part: dict = None,
    mcap_names: dict = None,
    **options,
) -> None:
    """Estimate speed and yaw rate for every scan of a recording with the bundled model (or --model).

    Example:

        lidarodom predict drive.pcap --out estimates.csv --plot estimates.png

        lidarodom predict ../shared/data/real/kitti_odom_mini --any-sensor --out kitti.csv   # VLP-16 model, HDL-64E

        lidarodom predict drive.pcap --out estimates.csv --filter

        lidarodom predict drive.pcap --out estimates.csv --smooth     # offline: each scan also from the next ones

        lidarodom predict drive.bag --mcap estimates.mcap --mcap-with-input --frame-id base_link   # -> estimates/

        lidarodom predict kitti_root --sequence 07 --jump 100 --n-scans 50 --out - | head   # CSV on stdout

    Where the recording has ground truth (poses, a ground-truth topic ...), the CSV also holds
    speed_kmh_true and yaw_rate_degs_true, and the plot draws it.
    """
    from lidarodom.inference.prediction_outputs import check_bag_input
    from lidarodom.inference.recording import predict_recording

    o = build(PredictOptions, _FLAGS, **options)
    to_stdout = str(o.out) == STDOUT
    set_output_mode(quiet=quiet, data_on_stdout=to_stdout)
    check_outputs(
        OutputFile("--out", None if to_stdout else o.out, CSV_SUFFIXES, "estimates.csv"),
        OutputFile("--plot", o.plot, FIGURE_SUFFIXES, "estimates.png"),
        OutputFile("--mcap", o.mcap, MCAP_SUFFIXES, "estimates.mcap"),
        force=o.force,
    )
    mcap_opts = ros.mcap_options(o.mcap, mcap_names)
    if o.mcap_with_input:
        with handle_errors(flag="--mcap-with-input:"):
            check_bag_input(recording, o.format, mcap=o.mcap)
    selection = opt.selection_from_options(part)
    predictor = _load_predictor(o.model, o.mirror)
    sigma = ros.model_sigma(predictor, mcap_names, required=o.mcap is not None)
    with handle_errors(), progress_bar("reading") as progress:
        task = progress.task_ids[0]
        run = predict_recording(
            recording,
            predictor,
            fmt=o.format,
            source_options={"scan_topic": o.scan_topic},
            check_rows=o.row_check,
            on_sequence=lambda name, n: progress.reset(task, total=n, description=f"sequence {name}"),
            on_frame=lambda: progress.advance(task),
            fallback_sigma=sigma,
            any_sensor=o.any_sensor,
            selection=selection,
        )
    if not run.rows:
        raise fail(f"{recording}: no estimate ({run.frames} frames read, {len(run.skipped)} unreadable or empty)")
    with handle_errors():
        run.apply(filtered=o.filtered, smoothed=o.smoothed)
    input_bag = recording if o.mcap_with_input else None
    bag = _write(run, open_data_output(o.out), o, sigma=sigma, input_bag=input_bag, mcap_options=mcap_opts)
    _summarise(run, "stdout" if to_stdout else o.out, o.plot, bag)


def _load_predictor(model: str, mirror: bool):
    """The model of ``--model``; a clear one-line error naming the flag when it cannot be loaded."""
    from lidarodom.inference import Predictor
    from lidarodom.models.checkpoint import CheckpointError

    try:
        return Predictor.load(model, mirror=mirror)
    except (CheckpointError, FileNotFoundError, ValueError, ImportError) as exc:
        text = str(exc)  # the checkpoint's errors start with its file name already
        raise fail(f"--model {text}" if text.startswith(str(model)) else f"--model {model}: {text}") from None


def _write(run, out, o, **options) -> Path | None:
    """The outputs (the library removes what it wrote if one fails); the bag folder written, if any."""
    options.update(mcap=o.mcap, plot=o.plot, force=o.force)
    from lidarodom.evaluation.plots import write_estimates_plot
    from lidarodom.inference.prediction_outputs import OutputWriteError, mcap_lines, write_prediction_outputs

    try:
        writer = write_prediction_outputs(run, out, draw_plot=write_estimates_plot, **options)
    except OutputWriteError as exc:
        raise fail(f"--{exc.option} {exc}") from None
    for line in mcap_lines(writer, with_input=options["input_bag"] is not None) if writer else ():
        console.print(escape(line), soft_wrap=True)
    return writer.bag if writer else None


def _summarise(run, out, plot: Path | None, bag: Path | None) -> None:
    """What was written and what to read the estimates with (on stderr when the CSV is on stdout)."""
    truth = " with the ground truth" if run.truth is not None else ""
    wrote = "".join(f", {name} [bold]{path}[/]" for name, path in (("plot", plot), ("bag", bag)) if path)
    console.print(f"{len(run.rows):,} estimates from {run.frames:,} frames{truth} -> [bold]{out}[/]{wrote}")
    if run.truth is None and run.why_no_truth:  # a recording without truth is fine: said, not warned
        console.print(f"no ground truth columns: {escape(run.why_no_truth)}", soft_wrap=True)
    if run.skipped:
        console.print(f"[yellow]{len(run.skipped)} unreadable or empty frame(s) skipped[/], e.g. {run.skipped[0]}")
    for warning in run.warnings:
        warn(warning)
