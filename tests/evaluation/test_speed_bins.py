"""The metrics per bin of true speed (known answers), and the report's per-bin and per-area tables."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidarodom.evaluation.metrics import speed_bin_metrics
from lidarodom.evaluation.report import write_reports
from lidarodom.evaluation.table import AREA_NAMES, area_label, breakdown
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

# five pairs, in report units: true speed, speed error, true yaw rate, yaw-rate error (estimate - truth)
TRUE_KMH = np.array([5.0, 15.0, 25.0, 30.0, 65.0])  # bins 0-20 (2), 20-40 (2), 60-80 (1); 40-60 empty
ERR_KMH = np.array([1.0, -3.0, 2.0, 2.0, -4.0])
TRUE_DEGS = np.array([0.0, 10.0, -5.0, 3.0, 1.0])
ERR_DEGS = np.array([2.0, 2.0, -1.0, 3.0, 0.5])
SIGMA_KMH = np.array([2.0, 2.0, 1.1, 3.0, 1.0])  # |err|/sigma: 0.5, 1.5, 1.8, 0.67, 4
SIGMA_DEGS = np.array([4.0, 1.5, 2.0, 1.0, 1.0])  # |err|/sigma: 0.5, 1.33, 0.5, 3, 0.5


def _si(kmh: np.ndarray, degs: np.ndarray) -> np.ndarray:
    return np.stack([kmh / MPS_TO_KMH, degs / RADS_TO_DEGS], axis=1)


TRUTH = _si(TRUE_KMH, TRUE_DEGS)
PRED = _si(TRUE_KMH + ERR_KMH, TRUE_DEGS + ERR_DEGS)
SIGMA = _si(SIGMA_KMH, SIGMA_DEGS)


def test_bins_of_20_kmh_by_true_speed_with_rms_bias_and_coverage_known_answers():
    bins = speed_bin_metrics(PRED, TRUTH, sigma=SIGMA)
    assert list(bins) == ["0-20 km/h", "20-40 km/h", "60-80 km/h"]  # in speed order; 40-60 has no pair
    assert [b["range_kmh"] for b in bins.values()] == [[0.0, 20.0], [20.0, 40.0], [60.0, 80.0]]
    assert [b["n"] for b in bins.values()] == [2, 2, 1]
    low, mid, high = bins.values()
    assert low["speed_kmh"]["rms"] == pytest.approx(math.sqrt((1 + 9) / 2))
    assert low["speed_kmh"]["bias"] == pytest.approx(-1.0)
    assert low["yaw_rate_degs"]["rms"] == pytest.approx(2.0) and low["yaw_rate_degs"]["bias"] == pytest.approx(2.0)
    assert mid["speed_kmh"]["rms"] == pytest.approx(2.0) and mid["speed_kmh"]["bias"] == pytest.approx(2.0)
    assert mid["yaw_rate_degs"]["rms"] == pytest.approx(math.sqrt((1 + 9) / 2))
    assert mid["yaw_rate_degs"]["bias"] == pytest.approx(1.0)
    assert high["speed_kmh"]["rms"] == pytest.approx(4.0) and high["speed_kmh"]["bias"] == pytest.approx(-4.0)
    assert high["yaw_rate_degs"]["rms"] == pytest.approx(0.5) and high["yaw_rate_degs"]["bias"] == pytest.approx(0.5)
    coverage = [
        [b[k][w] for k in ("speed_kmh", "yaw_rate_degs") for w in ("within_1sigma", "within_2sigma")]
        for b in bins.values()
    ]
    assert coverage == [[0.5, 1.0, 0.5, 1.0], [0.5, 1.0, 0.5, 0.5], [0.0, 0.0, 1.0, 1.0]]


def test_without_sigma_there_is_no_coverage_and_the_width_is_an_option():
    bins = speed_bin_metrics(PRED, TRUTH)
    assert set(bins["0-20 km/h"]["speed_kmh"]) == {"rms", "bias"}
    wide = speed_bin_metrics(PRED, TRUTH, bin_kmh=50.0)
    assert {k: b["n"] for k, b in wide.items()} == {"0-50 km/h": 4, "50-100 km/h": 1}
    assert wide["0-50 km/h"]["speed_kmh"]["bias"] == pytest.approx((1 - 3 + 2 + 2) / 4)


def test_a_speed_on_an_edge_opens_the_next_bin_and_an_empty_input_has_no_bin():
    truth = _si(np.array([20.0, 40.0, 0.0]), np.zeros(3))
    assert {k: b["n"] for k, b in speed_bin_metrics(truth, truth).items()} == {
        "0-20 km/h": 1,
        "20-40 km/h": 1,
        "40-60 km/h": 1,
    }
    assert speed_bin_metrics(np.zeros((0, 2)), np.zeros((0, 2))) == {}


def test_coverage_leaves_out_sigmas_that_are_not_finite_and_positive():
    sigma = SIGMA.copy()
    sigma[0] = [np.nan, 0.0]  # pair 0 (0-20 km/h) has no usable sigma: pair 1 alone counts there
    sigma[4] = [-1.0, np.inf]  # the 60-80 bin has none
    bins = speed_bin_metrics(PRED, TRUTH, sigma=sigma)
    assert bins["0-20 km/h"]["speed_kmh"]["within_1sigma"] == 0.0
    assert bins["0-20 km/h"]["speed_kmh"]["within_2sigma"] == 1.0
    assert bins["0-20 km/h"]["n"] == 2 and bins["0-20 km/h"]["speed_kmh"]["rms"] == pytest.approx(math.sqrt(5))
    assert all(math.isnan(v) for k, v in bins["60-80 km/h"]["speed_kmh"].items() if k.startswith("within"))


@pytest.mark.parametrize(
    ("pred", "truth", "sigma", "match"),
    [
        (np.zeros((3, 3)), np.zeros((3, 3)), None, r"\(N, 2\)"),
        (np.zeros(4), np.zeros(4), None, r"\(N, 2\)"),
        (np.zeros((3, 2)), np.zeros((4, 2)), None, r"\(N, 2\)"),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((2, 2)), "sigma must be"),
        (np.zeros((3, 2)), np.array([[1.0, 0], [-0.5, 0], [2, 0]]), None, "finite and >= 0"),
        (np.zeros((3, 2)), np.array([[1.0, 0], [np.nan, 0], [2, 0]]), None, "finite and >= 0"),
    ],
)
def test_shape_and_value_errors(pred, truth, sigma, match):
    with pytest.raises(ValueError, match=match):
        speed_bin_metrics(pred, truth, sigma=sigma)


@pytest.mark.parametrize("width", [0.0, -20.0, math.nan, math.inf, True, "20"])
def test_the_bin_width_must_be_a_finite_positive_number(width):
    with pytest.raises(ValueError, match="bin_kmh"):
        speed_bin_metrics(PRED, TRUTH, bin_kmh=width)


def test_the_options_are_keyword_only():
    with pytest.raises(TypeError):
        speed_bin_metrics(PRED, TRUTH, SIGMA)


def test_the_area_names_are_the_simulators_road_letters_and_the_town_areas():
    from lidarodom.sim.roads import AREA_LETTER, ROAD_KINDS

    assert {AREA_LETTER[kind]: kind for kind in ROAD_KINDS} == {k: v for k, v in AREA_NAMES.items() if k not in "AB"}
    assert area_label("H") == "H (highway)" and area_label("A") == "A (town area A)"
    assert area_label("unknown") == "unknown" and area_label("Z") == "Z"


def _metrics(table: dict, pred: np.ndarray, sigma: np.ndarray) -> dict:
    """The least a report needs around the breakdowns of two models."""
    models = {
        "network": {**breakdown(table, pred, sigma=sigma), "ms_per_frame": 1.0},
        "zero": {**breakdown(table, np.zeros_like(pred)), "ms_per_frame": 0.0},
    }
    return {
        "model": "odonet",
        "checkpoint": "model.pt",
        "data": "store",
        "spec": "paper",
        "n_transitions": len(pred),
        "sequences": ["01"],
        "paper_test_rms": {"speed_kmh": 3.61, "yaw_rate_degs": 2.8},
        "unseen_areas": ["T"],
        "trajectory": {},
        "models": models,
    }


def test_the_report_has_the_per_bin_table_and_names_each_areas_scene(tmp_path):
    table = {"sequence": np.array(["01"] * 5), "area": np.array(["A", "H", "H", "T", "H"]), "truth": TRUTH}
    metrics = _metrics(table, PRED, SIGMA)
    assert metrics["models"]["network"]["per_speed_bin"] == speed_bin_metrics(PRED, TRUTH, sigma=SIGMA)
    assert "within_1sigma" not in metrics["models"]["zero"]["per_speed_bin"]["0-20 km/h"]["speed_kmh"]
    assert set(metrics["models"]["network"]["per_area"]) == {"A", "H", "T"}  # the keys stay the tags
    write_reports(tmp_path, metrics, [])
    md = (tmp_path / "report.md").read_text()
    assert "## Per speed bin (true speed" in md
    assert "| network | 0-20 km/h | 2 | 2.24 | -1.00 | 0.50 | 1.00 | 2.00 | +2.00 | 0.50 | 1.00 |" in md
    assert "| zero | 60-80 km/h | 1 | 65.00 | -65.00 | – | – |" in md
    assert "| network | A (town area A) | 1 |" in md and "| network | H (highway) | 3 |" in md
    assert "| network | T (avenue) (unseen) | 1 |" in md
    assert "Per true-speed band" in md  # the existing tables stay
    assert "H (highway)" in (tmp_path / "report.html").read_text()
