"""``lidarodom demo``: the whole pipeline on the simulator's ``demo`` preset in under 10 minutes."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from lidarodom.cli.app import QUIET_OPTION, app, console, handle_errors, progress_bar, set_output_mode, summary_table

_STAGES = {
    "simulate": "simulate the drives into the store",
    "train": "train",
    "evaluate": "evaluate on the test drive",
}


class DemoProgress:
    """One progress bar per stage, fed by :func:`lidarodom.demo.run_demo`'s events."""

    COLUMNS = (
        TextColumn("{task.description:<28}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )

    def __init__(self) -> None:
        self.bar = progress_bar(_STAGES["simulate"], None, columns=self.COLUMNS, info="")
        self.tasks: dict[str, int] = {"simulate": self.bar.task_ids[0]}

    def __enter__(self) -> DemoProgress:
        self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.stop()

    def _task(self, stage: str, total: float) -> int:
        if stage not in self.tasks:
            self.tasks[stage] = self.bar.add_task(_STAGES[stage], total=total, info="")
        self.bar.update(self.tasks[stage], total=total)
        return self.tasks[stage]

    def __call__(self, event: dict) -> None:
        stage = event["stage"]
        if stage == "simulate":
            self.bar.update(
                self._task(stage, event["total"]),
                completed=event["done"],
                info=f"{event['done']:,}/{event['total']:,} frames",
            )
        elif stage == "train" and event.get("event") == "step":
            self.bar.update(
                self._task(stage, 1.0),
                completed=event["progress"],
                info=f"epoch {event['epoch']}, {event['samples_per_s']:.0f} samples/s, loss {event['loss']:.3f}",
            )
        elif stage == "train" and event.get("event") == "epoch":
            console.print(
                f"  epoch {event['epoch']}: validation RMS {event['val_rms_speed_kmh']:.2f} km/h, "
                f"{event['val_rms_yaw_degs']:.2f} deg/s"
            )
        elif stage == "evaluate":
            if "train" in self.tasks:
                self.bar.update(self.tasks["train"], completed=1.0)
            self.bar.update(self._task(stage, 1.0), completed=0.5)


def _table(result) -> Table:
    from lidarodom.evaluation.metrics import PAPER_TEST_RMS, PAPER_TRAIN_RMS

    headers = ("", "speed [km/h]", "yaw rate [deg/s]")
    table = summary_table("RMS error: this demo (simulated) beside the paper (real data)", headers, right=True)

    def ok(value: float, paper: float) -> str:
        return f"[green]{value:.2f}[/]" if value < paper else f"[red]{value:.2f}[/]"

    t = result.test
    table.add_row(
        "[bold]demo, test drive",
        ok(t["speed_kmh"]["rms"], PAPER_TEST_RMS["speed_kmh"]),
        ok(t["yaw_rate_degs"]["rms"], PAPER_TEST_RMS["yaw_rate_degs"]),
    )
    for area, m in result.by_area.items():
        table.add_row(f"  of which area {area}", f"{m['speed_kmh']['rms']:.2f}", f"{m['yaw_rate_degs']['rms']:.2f}")
    # the same estimates through the causal filter and the offline smoother (docs/evaluation.md)
    for label, f in (("causally filtered", result.filtered), ("smoothed offline", result.smoothed)):
        if f:
            table.add_row(f"  the same, {label}", f"{f['speed_kmh']['rms']:.2f}", f"{f['yaw_rate_degs']['rms']:.2f}")
    table.add_row(
        "[bold]paper, test drive", f"{PAPER_TEST_RMS['speed_kmh']:.2f}", f"{PAPER_TEST_RMS['yaw_rate_degs']:.2f}"
    )
    table.add_row(
        "demo, training drive", f"{result.train_rms['speed_kmh']:.2f}", f"{result.train_rms['yaw_rate_degs']:.2f}"
    )
    table.add_row(
        "paper, training drive", f"{PAPER_TRAIN_RMS['speed_kmh']:.2f}", f"{PAPER_TRAIN_RMS['yaw_rate_degs']:.2f}"
    )
    return table


@app.command("demo")
def demo_command(
    out: Path = typer.Option(
        Path("demo_out"),
        "--out",
        "-o",
        help="Folder for the store, run, plots and report: new, empty, or one the demo wrote (it holds "
        "lidarodom-demo.json), which it reuses.",
    ),
    budget: float = typer.Option(
        None, help="Fit the training into this many seconds in all (default: the demo recipe's fixed epochs)."
    ),
    seed: int = typer.Option(0, help="Seed of the simulation and the training."),
    preset: str = typer.Option("demo", help="Simulator preset: demo (default) or tiny (a quick check)."),
    config: str = typer.Option(
        "demo",
        "--config",
        help="Training recipe: demo (fine-tune the bundled model, one epoch) or demo-scratch (odonet, 50 epochs).",
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="Write into a folder the demo did not write: its report.md, metrics.json, speed.png, yaw_rate.png, "
        "store/, run/ and evaluation/ are replaced.",
    ),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Simulate the demo drives into a store, train (fine-tune the bundled model), evaluate on the unseen test drive.

    Prints the test RMS of speed (km/h) and yaw rate (deg/s) beside the paper's 3.61 km/h
    and 2.8 deg/s, and writes prediction-vs-truth plots (area B shaded) and a report.
    A folder that is not empty must be one the demo wrote (it reuses its store), else --force.

    Example:

        lidarodom demo --out demo_out

        lidarodom demo --out demo_scratch --config demo-scratch   # a network from nothing, 50 epochs
    """
    from lidarodom.demo import check_demo_folder, run_demo
    from lidarodom.training.config import load_config

    set_output_mode(quiet=quiet, data_on_stdout=False)
    with handle_errors(RuntimeError), _simulator_needed():
        check_demo_folder(out, force=force)  # before the progress bars: a refusal is all the output
        recipe = load_config(config)
        with DemoProgress() as progress:
            result = run_demo(
                out, budget_s=budget, seed=seed, preset=preset, config=recipe, progress=progress, force=force
            )
    console.print(_table(result))
    verdict = (
        "[green]beats both of the paper's test figures[/]"
        if result.beats_paper
        else "[yellow]does not beat both of the paper's test figures[/]"
    )
    console.print(
        f"{verdict}; {result.timings_s['total']:.0f} s in all "
        f"(simulate into the store {result.timings_s['simulate']:.0f} s, "
        f"train {result.timings_s['train']:.0f} s)"
    )
    for name, path in result.files.items():
        console.print(f"  {name:<14} {path}")


@contextmanager
def _simulator_needed() -> Iterator[None]:
    """A missing optional package is the simulator's (the demo runs on it): say so."""
    try:
        yield
    except ImportError as exc:
        raise ImportError(f"the simulator is not available ({exc})") from None
