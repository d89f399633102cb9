"""The terminal summary of a prediction run as plain lines: known answers."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from lidarodom.inference.prediction_outputs import summary_lines


def test_a_prediction_run_says_what_it_wrote_and_skipped() -> None:
    run = SimpleNamespace(
        rows=[1] * 1500,
        frames=1501,
        truth=None,
        why_no_truth="no poses",
        skipped=["f7: empty"],
        refined=(0, 0),
        registered=(0, 0),
    )
    assert summary_lines(run, "out.csv", plot=Path("p.png")) == [
        "1,500 estimates from 1,501 frames -> out.csv, plot p.png",
        "no ground truth columns: no poses",
        "1 unreadable or empty frame(s) skipped, e.g. f7: empty",
    ]
    run = SimpleNamespace(rows=[1], frames=2, truth=[0], why_no_truth="", skipped=[], refined=(3, 1), registered=(5, 2))
    assert summary_lines(run, "stdout", bag=Path("b")) == [
        "1 estimates from 2 frames with the ground truth -> stdout, bag b",
        "3 estimate(s) refined beyond the network's reach, 1 of them refused (not valid)",
        "3 of 5 pair(s) registered on their raw scans",
    ]
