"""The training's progress events and result as plain lines, bar fields and rows."""

from __future__ import annotations

from types import SimpleNamespace

from lidarodom.training.progress_view import bar_fields, checkpoint_line, event_lines, run_table


def test_events_give_known_lines_and_bar_fields() -> None:
    start = {
        "event": "start", "model": "odonet", "parameters": 12345, "device": "cpu", "precision": "fp32",
        "world_size": 1, "train_samples": 1000, "val_samples": 200, "split": "by sequence", "test_pairs": 300,
        "step": 5, "total_steps": 10, "start_epoch": 0,
    }  # fmt: skip
    assert event_lines(start) == [
        "odonet (12,345 parameters) on cpu (fp32, 1 process(es)): 1,000 training / 200 validation samples",
        "split by sequence (300 test pairs); recorded in split.json",
    ]
    assert bar_fields(start) == {"completed": 0.5, "step": 5, "epoch": 1, "visible": True}
    epoch = {
        "event": "epoch", "epoch": 3, "train_loss": 0.12345, "val_rms_speed_kmh": 1.5, "val_rms_yaw_degs": 0.25,
        "samples_per_s": 99.6, "best": True,
    }  # fmt: skip
    assert event_lines(epoch) == ["epoch   3: loss 0.1235  val RMS 1.50 km/h, 0.25 deg/s  100 samples/s best"]
    assert bar_fields(epoch) is None
    step = {"event": "step", "step": 7, "epoch": 2, "samples_per_s": 50.0, "loss": 0.3, "progress": 0.7}
    assert event_lines(step) == [] and bar_fields(step) == {
        "completed": 0.7, "step": 7, "epoch": 2, "rate": 50.0, "loss": 0.3,
    }  # fmt: skip


def test_the_run_table_and_the_checkpoints_written(tmp_path) -> None:
    row = {"epoch": 4, "val_rms_speed_kmh": 1.234, "val_rms_yaw_degs": 0.5}
    table = run_table(SimpleNamespace(run_dir="runs/a", stopped="completed", best=row, last=None))
    assert table["title"] == "run runs/a (completed)" and table["rows"] == [("best", "4", "1.23", "0.50")]
    assert checkpoint_line(tmp_path) == f"checkpoints: none; log: {tmp_path / 'metrics.jsonl'}"
    (tmp_path / "last.pt").write_bytes(b"")
    assert checkpoint_line(tmp_path).startswith(f"checkpoints: {tmp_path / 'last.pt'}; log:")
