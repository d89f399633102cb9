"""What :func:`lidarodom.training.loop.train`'s progress events and result show: plain lines, bar fields, rows.

The command line renders them; nothing here prints.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["bar_fields", "checkpoint_line", "event_lines", "run_table"]


def event_lines(event: dict) -> list[str]:
    """The lines one progress event prints: the run's set-up at ``start``, one line per ``epoch``."""
    kind = event["event"]
    if kind == "start":
        samples = f"{event['train_samples']:,} training / {event['val_samples']:,} validation samples"
        return [
            f"{event['model']} ({event['parameters']:,} parameters) on {event['device']} "
            f"({event['precision']}, {event['world_size']} process(es)): {samples}",
            f"split {event['split']} ({event['test_pairs']:,} test pairs); recorded in split.json",
        ]
    if kind == "epoch":
        return [
            f"epoch {event['epoch']:>3}: loss {event['train_loss']:.4f}  val RMS "
            f"{event['val_rms_speed_kmh']:.2f} km/h, {event['val_rms_yaw_degs']:.2f} deg/s  "
            f"{event['samples_per_s']:.0f} samples/s{' best' if event['best'] else ''}"
        ]
    return []


def bar_fields(event: dict) -> dict | None:
    """The progress bar's fields after an event (completed: the run's share done, step, epoch, rate, loss,
    visible); None: the bar stays.  The bar shows the run's progress: steps, or the clock of a time budget."""
    kind = event["event"]
    if kind == "start":
        done = event["step"] / max(event["total_steps"], 1)
        return {"completed": done, "step": event["step"], "epoch": event["start_epoch"] + 1, "visible": True}
    if kind == "step":
        fields = {"step": event["step"], "epoch": event["epoch"], "rate": event["samples_per_s"], "loss": event["loss"]}
        return {"completed": event["progress"], **fields}
    return None


def run_table(result) -> dict:
    """The summary of a run (a :class:`~lidarodom.training.loop.TrainResult`): its best and last epochs'
    validation RMS, as a table's title, headers and rows (text)."""
    rows = [
        (name, str(row["epoch"]), f"{row['val_rms_speed_kmh']:.2f}", f"{row['val_rms_yaw_degs']:.2f}")
        for name, row in (("best", result.best), ("last", result.last))
        if row
    ]
    headers = ("", "epoch", "val RMS speed [km/h]", "val RMS yaw rate [deg/s]")
    return {"title": f"run {result.run_dir} ({result.stopped})", "headers": headers, "rows": rows, "right": True}


def checkpoint_line(out: Path) -> str:
    """The checkpoints a run folder holds (only what is there) and its log."""
    written = [str(out / n) for n in ("best.pt", "last.pt") if (out / n).is_file()]
    return f"checkpoints: {', '.join(written) or 'none'}; log: {out / 'metrics.jsonl'}"
