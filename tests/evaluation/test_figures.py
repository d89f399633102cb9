"""Per-sequence figures: up to the cap each sequence gets its own; those beyond it are logged."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from lidarodom.evaluation import figures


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
    assert figures.MAX_SEQUENCE_FIGURES >= 7


@pytest.mark.slow
def test_sequences_up_to_the_cap_get_figures_and_the_rest_are_logged_as_left_out(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(figures, "MAX_SEQUENCE_FIGURES", 2)  # 3 sequences: 2 plotted, 1 logged
    table, preds, tracks = _table(3, per_sequence=3)
    with caplog.at_level(logging.WARNING, logger="lidarodom.evaluation.figures"):
        written = {file for _, file in figures.write_all(tmp_path, table, preds, tracks)}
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
