"""``lidarodom evaluate``: a checkpoint on a store or a recording, with baselines and a report."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt


@cli.app.command("evaluate")
@opt.PART_OPTIONS
@opt.predict_options("mirror", "format", "any_sensor")
def evaluate_command(
    checkpoint: Path = typer.Argument(..., help="A trained checkpoint (RUN/best.pt)."),
    data: Path = typer.Argument(..., help="A store, or any readable recording (converted with the checkpoint's spec)."),
    out: Path = typer.Option(Path("report"), "--out", "-o", help="Report folder to write."),
    baseline: str = typer.Option(
        "constant,zero", help="Comma-separated: kiss-icp, kiss-icp-fov, constant, zero ('' for none)."
    ),
    role: str = typer.Option(
        None, help="Only sequences with this role (default: 'test' when the store has any, else all)."
    ),
    force: bool = typer.Option(False, "--force", help="Write the report into --out even if it is not a report folder."),
    filtered: bool = typer.Option(
        True,
        "--filter/--no-filter",
        help="Also report the estimates through the causal filter and the offline smoother (sigma head).",
    ),
    row_check: bool = typer.Option(
        True,
        "--row-check/--no-row-check",
        help="Refuse data whose sensor leaves rows of the model's image empty over the first 50 scans.",
    ),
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

    selection = opt.selection_from_options(part)
    names = [b.strip() for b in baseline.split(",") if b.strip()]
    with cli.handle_errors(CheckpointError), cli.console.status("evaluating ...") as status:
        result = evaluate(
            checkpoint,
            data,
            out,
            baselines=names,
            roles=[role] if role else None,
            mirror=options["mirror"],
            fmt=options["format"],
            on_step=lambda msg: status.update(f"evaluating: {msg} ..."),
            force=force,
            any_sensor=options["any_sensor"],
            filtered=filtered,
            row_check=row_check,
            selection=selection,
        )
    cli.warn(*result.metrics.get("warnings", []))
    cli.show(*summary(result.metrics))
    cli.console.print(f"report: [bold]{out / 'report.html'}[/] (also report.md, metrics.json, predictions*.csv, *.png)")
