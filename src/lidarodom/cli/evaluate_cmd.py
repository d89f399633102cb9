"""``lidarodom evaluate``: a checkpoint on a store or a recording, with baselines and a report."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt
from lidarodom.cli.model_options import options_from
from lidarodom.evaluation.options import EvaluateOptions

FLAGS = {"filtered": "--filter/--no-filter"}  # the field whose flag is not --kebab-case of its name


@cli.app.command("evaluate")
@options_from(EvaluateOptions, short={"out": "-o"}, flags=FLAGS, plain=("force",), last=True)
@opt.PART_OPTIONS
@opt.predict_options("mirror", "format", "any_sensor")
def evaluate_command(
    checkpoint: Path = typer.Argument(..., help="A trained checkpoint (RUN/best.pt)."),
    data: Path = typer.Argument(..., help="A store, or any readable recording (converted with the checkpoint's spec)."),
    part: dict = None,
    **options,
) -> None:
    """Evaluate like the paper (RMS in km/h and deg/s, Figures 6 and 7) and beyond (breakdowns, drift, baselines).

    Example:

        lidarodom evaluate runs/demo/best.pt demo_out/store --out report --baseline kiss-icp,kiss-icp-fov,constant,zero

        lidarodom evaluate default kitti_root --sequence 07 --jump 100 --n-scans 200 --out report_07
    """
    from lidarodom.evaluation import evaluate
    from lidarodom.evaluation.report import summary
    from lidarodom.models.checkpoint import CheckpointError

    out, role, fmt = options.pop("out"), options.pop("role"), options.pop("format")
    names = [b.strip() for b in options.pop("baseline").split(",") if b.strip()]
    options.update(baselines=names, roles=[role] if role else None, fmt=fmt, selection=opt.selection_from_options(part))
    with cli.handle_errors(CheckpointError), cli.console.status("evaluating ...") as status:
        result = evaluate(checkpoint, data, out, on_step=lambda msg: status.update(f"evaluating: {msg} ..."), **options)
    cli.warn(*result.metrics.get("warnings", []))
    cli.show(*summary(result.metrics))
    cli.console.print(f"report: [bold]{out / 'report.html'}[/] (also report.md, metrics.json, predictions*.csv, *.png)")
