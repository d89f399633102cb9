"""``lidarodom predict``: the bundled (or any) model over a recording -> a CSV of estimates per scan."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt
from lidarodom.cli.model_options import build, options_from
from lidarodom.inference.predict_options import PredictOptions

_FLAGS = {"filtered": "--filter", "smoothed": "--smooth"}  # the fields whose flag is not --kebab-case of the name
PLAIN = ("any_sensor", "mcap_with_input", "force")  # flags without a --no- form


@cli.app.command("predict")
@opt.PART_OPTIONS
@opt.ROS_OPTIONS
@options_from(PredictOptions, flags=_FLAGS, short={"out": "-o", "model": "-m"}, plain=PLAIN)
def predict_command(
    recording: Path = typer.Argument(..., help="A recording (KITTI, pcap, bag, PCD folder, simulator) or a store."),
    quiet: bool = cli.QUIET_OPTION,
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
    from lidarodom.inference.prediction_outputs import check_bag_input, summary_lines
    from lidarodom.inference.recording import predict_recording

    o = build(PredictOptions, _FLAGS, **options)
    to_stdout = str(o.out) == cli.STDOUT
    cli.set_output_mode(quiet=quiet, data_on_stdout=to_stdout)
    cli.check_outputs(
        cli.OutputFile("--out", None if to_stdout else o.out, cli.Suffixes.CSV, "estimates.csv"),
        cli.OutputFile("--plot", o.plot, cli.Suffixes.FIGURE, "estimates.png"),
        cli.OutputFile("--mcap", o.mcap, cli.Suffixes.MCAP, "estimates.mcap"),
        force=o.force,
    )
    mcap_opts = opt.mcap_options(o.mcap, mcap_names)
    if o.mcap_with_input:
        with cli.handle_errors(flag="--mcap-with-input:"):
            check_bag_input(recording, o.format, mcap=o.mcap)
    selection = opt.selection_from_options(part)
    predictor = _load_predictor(o)
    sigma = opt.model_sigma(predictor, mcap_names, required=o.mcap is not None)
    with cli.handle_errors(), cli.progress_bar("reading") as progress:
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
        raise cli.fail(f"{recording}: no estimate ({run.frames} frames read, {len(run.skipped)} unreadable or empty)")
    with cli.handle_errors():
        run.apply(filtered=o.filtered, smoothed=o.smoothed)
    bag = _write(run, recording, o, sigma=sigma, mcap_options=mcap_opts)
    cli.show(*summary_lines(run, "stdout" if to_stdout else o.out, plot=o.plot, bag=bag))
    cli.warn(*run.warnings)


def _load_predictor(o):
    """The model of ``--model``; a clear one-line error naming the flag when it cannot be loaded."""
    from lidarodom.inference.prediction_outputs import load_predictor

    with cli.handle_errors(flag="--model"):
        return load_predictor(o.model, mirror=o.mirror, refine=o.refine)


def _write(run, recording: Path, o, **options) -> Path | None:
    """The outputs (the library removes what it wrote if one fails); the bag folder written, if any."""
    input_bag = recording if o.mcap_with_input else None
    options.update(mcap=o.mcap, plot=o.plot, force=o.force, input_bag=input_bag)
    from lidarodom.evaluation.plots import write_estimates_plot
    from lidarodom.inference.prediction_outputs import OutputWriteError, mcap_lines, write_prediction_outputs

    try:
        writer = write_prediction_outputs(run, cli.open_data_output(o.out), draw_plot=write_estimates_plot, **options)
    except OutputWriteError as exc:
        raise cli.fail(f"--{exc.option} {exc}") from None
    cli.show(*(mcap_lines(writer, with_input=input_bag is not None) if writer else ()))
    return writer.bag if writer else None
