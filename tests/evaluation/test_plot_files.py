"""Per-sequence figures: up to the cap each sequence gets its own, those beyond it are logged; predict's plot."""

from __future__ import annotations

import logging

import matplotlib.pyplot as plt
import numpy as np
import pytest

from lidarodom.evaluation import plot_files


def _table(n_sequences: int, per_sequence: int = 5):
    names = [f"{i:02d}" for i in range(n_sequences)]
    seq = np.repeat(names, per_sequence)
    t = np.tile(0.1 * np.arange(1, per_sequence + 1), n_sequences)
    truth = np.column_stack([np.full(len(seq), 10.0), np.full(len(seq), 0.1)])
    table = {"sequence": seq, "t": t, "area": np.full(len(seq), ""), "unseen": np.zeros(len(seq), bool), "truth": truth}
    track = np.column_stack([np.arange(per_sequence + 1.0), np.zeros(per_sequence + 1), np.zeros(per_sequence + 1)])
    tracks = {name: {"truth": track, "network": track * 1.1} for name in names}
    return table, {"network": truth * 1.05}, tracks


def test_the_cap_keeps_all_seven_sequences_of_kitti_odom_mini():
    assert plot_files.MAX_SEQUENCE_FIGURES >= 7


@pytest.mark.slow
def test_sequences_up_to_the_cap_get_figures_and_the_rest_are_logged_as_left_out(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(plot_files, "MAX_SEQUENCE_FIGURES", 2)  # 3 sequences: 2 plotted, 1 logged
    table, preds, tracks = _table(3, per_sequence=3)
    with caplog.at_level(logging.WARNING, logger="lidarodom.evaluation.plot_files"):
        written = {file for _, file in plot_files.write_all(tmp_path, table, preds, tracks)}
    assert {"speed_00.png", "yaw_rate_01.png", "trajectory_01.png"} <= written
    assert not any("02" in file for file in written) and not (tmp_path / "speed_02.png").exists()
    assert "left out: 02" in caplog.text


def test_unseen_areas_are_those_no_training_sequence_visits():
    from types import SimpleNamespace

    from lidarodom.evaluation.run import training_areas

    seq = lambda role, areas: SimpleNamespace(role=role, areas=np.array(areas))  # noqa: E731 - a tiny fixture
    store = SimpleNamespace(sequences=[seq("train", ["A", "A", "town"]), seq("test", ["A", "B", "fields"])])
    assert training_areas(store) == {"A", "town"}  # the test drive's own areas do not count as seen
    assert training_areas(SimpleNamespace(sequences=[seq("test", ["B"])])) == set()


def _prediction_run(truth: bool = True):
    from lidarodom.inference.estimate import Estimate
    from lidarodom.inference.recording import PredictionRun
    from lidarodom.inference.uncertainty import ModelSigma

    run = PredictionRun(fallback_sigma=ModelSigma(1.0, 0.05, "validation_rms"))
    for k in range(6):
        run.add("00", k + 1, Estimate(10.0 + k, 0.1, 0.1 * (k + 1), 0.0, 0.1))
    if truth:
        run.truth = np.column_stack([np.full(6, 40.0), np.full(6, 6.0)])
    return run


def test_predict_plot_draws_the_sigma_band_the_truth_and_the_smoothed_line():
    from matplotlib.collections import PolyCollection

    from lidarodom.evaluation.plots import plot_estimates

    run = _prediction_run()
    run.apply_smoother()
    fig = plot_estimates(run)
    speed_ax, yaw_ax = fig.axes[:2]
    lines = {line.get_label(): line for line in speed_ax.get_lines()}
    assert set(lines) == {"network", "smoothed", "ground truth"}
    np.testing.assert_allclose(lines["network"].get_ydata(), 36.0 + 3.6 * np.arange(6), atol=1e-9)
    np.testing.assert_allclose(lines["ground truth"].get_ydata(), 40.0)
    np.testing.assert_allclose(lines["smoothed"].get_ydata(), run.smoothed[:, 0])
    band = [c for c in speed_ax.collections if isinstance(c, PolyCollection)]
    assert len(band) == 1  # ±1σ: 1 m/s is 3.6 km/h either side of the estimate
    ys = band[0].get_paths()[0].vertices[:, 1]
    assert ys.min() == pytest.approx(36.0 - 3.6) and ys.max() == pytest.approx(36.0 + 5 * 3.6 + 3.6)
    assert {line.get_label() for line in yaw_ax.get_lines()} == {"network", "smoothed", "ground truth"}
    legend = [t.get_text() for t in speed_ax.get_legend().get_texts()]
    assert legend == ["network", "±1σ", "smoothed", "ground truth"]
    plt.close(fig)


def test_predict_plot_without_truth_or_sigma_draws_the_estimates_alone():
    from lidarodom.evaluation.plots import plot_estimates

    run = _prediction_run(truth=False)
    run.rows = [(*r[:5], float("nan"), float("nan"), *r[7:]) for r in run.rows]  # no sigma anywhere
    fig = plot_estimates(run)
    assert [line.get_label() for line in fig.axes[0].get_lines()] == ["network"] and not fig.axes[0].collections
    plt.close(fig)
