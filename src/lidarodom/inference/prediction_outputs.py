"""What a prediction run writes: the rosbag2 of ROS 2 messages, a plot, and the CSV last.

The CSV goes last (to a path, or to a stream such as stdout) so that a failure leaves no
half output; a failed write removes the outputs already written, the bag folder included.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from lidarodom.errors import LidarodomError

__all__ = [
    "OutputWriteError",
    "check_bag_input",
    "load_predictor",
    "mcap_lines",
    "summary_lines",
    "write_csv",
    "write_prediction_outputs",
]


class OutputWriteError(LidarodomError):
    """One output could not be written; ``option`` names which (``mcap``, ``plot``)."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


def load_predictor(model: str, *, mirror: bool = False, refine: bool = True):
    """:meth:`Predictor.load <lidarodom.inference.Predictor.load>`, refining beyond the network's reach
    when ``refine`` (:mod:`lidarodom.inference.refine`); a model that cannot be loaded is a
    ``ValueError`` whose message starts with its name or file."""
    from lidarodom.inference import Predictor
    from lidarodom.models.checkpoint import CheckpointError

    try:
        predictor = Predictor.load(model, mirror=mirror)
        predictor.use_refinement(refine)
        return predictor
    except (CheckpointError, FileNotFoundError, ValueError, ImportError) as exc:
        text = str(exc)  # the checkpoint's errors start with its file name already
        raise ValueError(text if text.startswith(str(model)) else f"{model}: {text}") from None


def check_bag_input(recording: str | os.PathLike, fmt: str, *, mcap: Path | None) -> None:
    """Refuse to copy a recording's messages into a bag without a bag to write, or from one that is no ROS bag."""
    from lidarodom.sources import guess_format

    if mcap is None:
        raise ValueError("needs --mcap FILE")
    kind = guess_format(recording) if fmt == "auto" else fmt
    if kind != "rosbag":
        raise ValueError(f"{recording} is a {kind} recording, not a ROS bag; drop the flag")


def write_csv(run, out: Path | TextIO) -> None:
    """The CSV to its file, or to a stream; a reader that stops early (``| head``) is no error."""
    try:
        run.write_csv(out)
        if out is sys.stdout:
            out.flush()
    except BrokenPipeError:
        with contextlib.suppress(OSError, ValueError, AttributeError):  # no fileno: a test's captured stream
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit


def write_prediction_outputs(
    run,
    out: Path | TextIO,
    *,
    mcap: Path | None = None,
    plot: Path | None = None,
    draw_plot: Callable[[object, Path], Path] | None = None,
    sigma=None,
    input_bag: Path | None = None,
    mcap_options: dict | None = None,
    force: bool = False,
):
    """The bag (``mcap``: its rosbag2 folder is written), the plot (drawn by ``draw_plot``), then the CSV.

    Returns the MCAP writer (its ``bag`` is the folder written), or None without ``mcap``.
    ``force`` replaces an earlier lidarodom bag.  On any failure the outputs already written
    are removed; a failed bag or plot raises :class:`OutputWriteError` naming it.
    """
    written: list[Path] = []
    writer = None
    try:
        if mcap is not None:
            options = {"sigma": sigma, "input_bag": input_bag, "force": force, **(mcap_options or {})}
            writer = _step("mcap", mcap, run.write_mcap, mcap, **options)
            written.append(writer.bag)
        if plot is not None and draw_plot is not None:
            written.append(_step("plot", f"{plot}: could not draw the plot", draw_plot, run, plot))
        write_csv(run, out)
    except BaseException:
        for path in written:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        raise
    return writer


def _step(option: str, where: object, write: Callable, *args, **kwargs):
    try:
        return write(*args, **kwargs)
    except (LidarodomError, ValueError, ImportError, OSError) as exc:
        raise OutputWriteError(option, f"{where}: {exc}") from None


def mcap_lines(writer, *, with_input: bool) -> list[str]:
    """What the bag holds, one line each (the markup is the caller's)."""
    copied = f" and {writer.copied:,} input messages" if with_input else ""
    sources = ", ".join(sorted(writer.sigma_sources)) or "none"
    lines = [f"{writer.written:,} twist + odometry messages{copied} -> {writer.bag} (sigma: {sources})"]
    if writer.flagged:
        lines.append(f"{len(writer.flagged)} estimate(s) not in the bag (no finite sigma), e.g. {writer.flagged[0]}")
    return lines


def summary_lines(run, out, *, plot: Path | None = None, bag: Path | None = None) -> list[str]:
    """What a run wrote (``out``: the CSV's path, or ``stdout``) and what it could not read, one line each."""
    truth = " with the ground truth" if run.truth is not None else ""
    wrote = "".join(f", {name} {path}" for name, path in (("plot", plot), ("bag", bag)) if path)
    lines = [f"{len(run.rows):,} estimates from {run.frames:,} frames{truth} -> {out}{wrote}"]
    if run.truth is None and run.why_no_truth:  # a recording without truth is fine: said, not warned
        lines.append(f"no ground truth columns: {run.why_no_truth}")
    if run.skipped:
        lines.append(f"{len(run.skipped)} unreadable or empty frame(s) skipped, e.g. {run.skipped[0]}")
    if run.refined[0]:
        refined, refused = run.refined
        lines.append(
            f"{refined:,} estimate(s) refined beyond the network's reach, {refused:,} of them refused (not valid)"
        )
    if run.registered[0]:
        registered, refused = run.registered
        lines.append(f"{registered - refused:,} of {registered:,} pair(s) registered on their raw scans")
    return lines
