"""``lidarodom demo``: the whole pipeline on the simulator's ``demo`` preset in under 10 minutes."""

from __future__ import annotations

import functools

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.demo import DemoOptions

COLUMNS = ("{task.description:<28}", "bar", "{task.fields[info]}", "elapsed", "ETA", "left")


def _on_event(bar, tasks: dict[str, int], event: dict) -> None:
    """One bar per stage, fed by :func:`lidarodom.demo.run_demo`'s events (:func:`lidarodom.demo.progress_view`)."""
    from lidarodom.demo import STAGES, progress_view

    if event["stage"] not in tasks:
        tasks[event["stage"]] = bar.add_task(STAGES[event["stage"]], total=1.0, info="")
    updates, line = progress_view(event)
    for stage, fields in updates:
        if stage in tasks:
            bar.update(tasks[stage], **fields)
    cli.show(line)


@cli.app.command("demo")
@options_from(DemoOptions, short={"out": "-o"}, plain=("force",))
def demo_command(quiet: bool = cli.QUIET_OPTION, **o) -> None:
    """Simulate the demo drives into a store, train (fine-tune the bundled model), evaluate on the unseen test drive.

    Prints the test RMS of speed (km/h) and yaw rate (deg/s) beside the paper's 3.61 km/h
    and 2.8 deg/s, and writes prediction-vs-truth plots (area B shaded) and a report.
    A folder that is not empty must be one the demo wrote (it reuses its store), else --force.

    Example:

        lidarodom demo --out demo_out

        lidarodom demo --out demo_scratch --config demo-scratch   # a network from nothing, 50 epochs
    """
    from lidarodom.demo import STAGES, check_demo_folder, comparison_table, run_demo, summary_lines
    from lidarodom.training.config import load_config

    out = o.pop("out")
    with cli.handle_errors(RuntimeError):
        check_demo_folder(out, force=o["force"])  # before the progress bars: a refusal is all the output
        o["config"] = load_config(o["config"])  # the recipe's name -> the recipe
        with cli.progress_bar(STAGES["simulate"], None, columns=COLUMNS, info="") as bar:
            progress = functools.partial(_on_event, bar, {"simulate": bar.task_ids[0]})
            result = run_demo(out, budget_s=o.pop("budget"), progress=progress, **o)
    cli.show(comparison_table(result), *summary_lines(result))
