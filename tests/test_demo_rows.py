"""`comparison_rows`: the demo's RMS beside the paper's, as the summary table shows them."""

from __future__ import annotations

from types import SimpleNamespace

from lidarodom.demo import comparison_rows
from lidarodom.evaluation.metrics import PAPER_TEST_RMS, PAPER_TRAIN_RMS


def _metric(speed: float, yaw: float) -> dict:
    return {"speed_kmh": {"rms": speed}, "yaw_rate_degs": {"rms": yaw}}


def test_the_rows_compare_the_test_drive_with_the_paper_value_by_value() -> None:
    result = SimpleNamespace(
        test=_metric(1.0, 9.0),
        by_area={"A": _metric(0.5, 1.5)},
        filtered=_metric(0.9, 2.0),
        smoothed=None,
        train_rms={"speed_kmh": 0.3, "yaw_rate_degs": 0.4},
    )
    rows = comparison_rows(result)
    assert rows[0] == ("demo, test drive", 1.0, 9.0, (True, False))  # speed beats the paper, yaw rate does not
    assert [r[0] for r in rows[1:]] == [
        "  of which area A",
        "  the same, causally filtered",
        "paper, test drive",
        "demo, training drive",
        "paper, training drive",
    ]
    assert rows[3][1:3] == (PAPER_TEST_RMS["speed_kmh"], PAPER_TEST_RMS["yaw_rate_degs"])
    assert rows[-1][1:] == (PAPER_TRAIN_RMS["speed_kmh"], PAPER_TRAIN_RMS["yaw_rate_degs"], None)
