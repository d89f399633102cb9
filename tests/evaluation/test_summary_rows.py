"""The evaluation's and the sigma refit's terminal summaries as plain rows and lines: known answers."""

from __future__ import annotations

from types import SimpleNamespace

from lidarodom.evaluation.report import summary
from lidarodom.evaluation.sigma_refit import factor_table


def test_the_evaluation_summary() -> None:
    overall = {"speed_kmh": {"rms": 1.234}, "yaw_rate_degs": {"rms": 0.5}}
    calibration = {"within_1sigma": 0.7, "within_2sigma": 0.95, "sigma_error_corr": 0.25}
    metrics = {
        "evaluated_on": "s.store", "n_transitions": 10, "sequences": ["00", "01"],
        "models": {"network": {"overall": overall, "ms_per_frame": 2.0}},
        "paper_test_rms": {"speed_kmh": 3.61, "yaw_rate_degs": 2.8},
        "calibration": {"overall": {"speed_kmh": calibration}},
    }  # fmt: skip
    line, table, sigma = summary(metrics)
    assert line == "evaluated on s.store" and table["title"] == "10 transitions of 00, 01"
    assert table["rows"][0] == ["network", "1.23", "0.50", "2.00"] and table["right"] is True
    assert sigma == (
        "sigma of the speed: 70% of errors within 1σ, 95% within 2σ (ideal 68 %, 95 %); corr(σ, |error|) +0.25"
    )
    assert len(summary({**metrics, "calibration": None})) == 2


def test_the_factor_table() -> None:
    cal = {
        "speed": {"within_1sigma": 0.5, "within_2sigma": 0.9},
        "yaw_rate": {"within_1sigma": 0.6, "within_2sigma": 1},
    }
    result = SimpleNamespace(pairs=120, scale_before=(1.0, 1.0), scale_after=(1.5, 0.75), before=cal, after=cal)
    table = factor_table(result, "held_out.store")
    assert table["title"] == "sigma factors fitted on 120 transitions of held_out.store"
    assert table["rows"] == [
        ("speed, before", "1.000", "50%", "90%"),
        ("speed, after", "1.500", "50%", "90%"),
        ("yaw rate, before", "1.000", "60%", "100%"),
        ("yaw rate, after", "0.750", "60%", "100%"),
    ]
