"""What ``lidarodom adapt`` shows of an adaptation, as plain lines: a known answer."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from lidarodom.adapt.report import summary_lines


def test_one_line_per_recording_and_one_for_the_files() -> None:
    rec = SimpleNamespace(label="drive", usable_pairs=9, before={"holdout": (2.0, 1.0)}, after={"holdout": (1.5, 0.5)})
    result = SimpleNamespace(
        recordings=[rec], chosen_candidate=1, checkpoint="r/best.pt", run_dir=Path("r"), seconds=61
    )
    assert summary_lines(result) == [
        "drive: 9 pairs; against the teacher (held out) 2.00 -> 1.50 km/h, 1.00 -> 0.50 deg/s",
        f"candidate kept: 1 (0: the initial layer); written: r/best.pt and {Path('r') / 'adapt_report.md'} (61 s)",
    ]
