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


def test_the_table_and_the_progress_view_are_plain_text() -> None:
    from lidarodom.demo import comparison_table, progress_view, summary_lines

    result = SimpleNamespace(
        test=_metric(1.0, 9.0),
        by_area={},
        filtered=None,
        smoothed=None,
        train_rms={"speed_kmh": 0.3, "yaw_rate_degs": 0.4},
        beats_paper=False,
        timings_s={"total": 61.2, "simulate": 20.4, "train": 30.0},
        files={"report": "out/report.md"},
    )
    table = comparison_table(result)
    assert table["headers"] == ("", "speed [km/h]", "yaw rate [deg/s]") and table["right"] is True
    assert table["rows"][0] == ("demo, test drive", "1.00", "9.00")
    assert summary_lines(result) == [
        "does not beat both of the paper's test figures; 61 s in all (simulate into the store 20 s, train 30 s)",
        "  report         out/report.md",
    ]
    assert progress_view({"stage": "simulate", "done": 1200, "total": 4000}) == (
        [("simulate", {"total": 4000, "completed": 1200, "info": "1,200/4,000 frames"})],
        None,
    )
    epoch = {"stage": "train", "event": "epoch", "epoch": 2, "val_rms_speed_kmh": 1.234, "val_rms_yaw_degs": 0.5}
    assert progress_view(epoch) == ([], "  epoch 2: validation RMS 1.23 km/h, 0.50 deg/s")
    assert progress_view({"stage": "evaluate"})[0] == [("train", {"completed": 1.0}), ("evaluate", {"completed": 0.5})]
