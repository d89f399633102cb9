"""The README's real-data workflow on kitti_odom_mini: build, train (default recipe), evaluate.

A store built from a real recording has no roles; the default split is by time per
sequence, recorded in split.json and the checkpoint, and evaluate scores the test part.
Tiny: 2 epochs, fp32 pinned (run.precision), so it is the same on every CPU.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from _shared import KITTI_MINI_SEQUENCES
from lidarodom.cli import app

runner = CliRunner()


def _ok(argv):
    result = runner.invoke(app, [str(a) for a in argv], terminal_width=200)
    assert result.exit_code == 0, result.output
    return " ".join(result.output.split())


@pytest.mark.slow
def test_build_train_evaluate_on_kitti_mini(kitti_mini, tmp_path):
    store, run, report = tmp_path / "st", tmp_path / "run", tmp_path / "report"
    _ok(["build", kitti_mini, "--out", store])
    fast = tmp_path / "fast.toml"  # the default recipe, shortened and pinned to fp32
    fast.write_text('recipe = "default"\n[run]\nprecision = "fp32"\ndevice = "cpu"\n[optim]\nepochs = 2\n')
    out = _ok(["train", store, "--out", run, "--config", fast])
    assert "split by time, per sequence" in out and "test pairs" in out
    split = json.loads((run / "split.json").read_text())
    assert split["kind"] == "time" and sorted(split["parts"]["test"]) == sorted(KITTI_MINI_SEQUENCES)
    assert split["pairs"] == {"train": 49, "val": 7, "test": 7}  # 9 pairs a sequence: 7 / 1 / 1
    out = _ok(["evaluate", run / "best.pt", store, "--out", report, "--baseline", "constant,zero"])
    assert "evaluated on the run's test split" in out
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["n_transitions"] == 7 and metrics["sensors"] == {"model": ["hdl64e"], "data": ["hdl64e"]}


@pytest.mark.slow
def test_split_by_sequence(kitti_mini, tmp_path):
    store = tmp_path / "st"
    _ok(["build", kitti_mini, "--out", store])
    fast = tmp_path / "fast.toml"
    fast.write_text('[run]\nprecision = "fp32"\ndevice = "cpu"\n[optim]\nepochs = 1\n')
    out = _ok(["train", store, "--out", tmp_path / "run", "--config", fast, "--split", "seq:01,02/05/07"])
    assert "by sequence: train 01, 02; val 05; test 07" in out
    split = json.loads((tmp_path / "run" / "split.json").read_text())
    assert split["pairs"] == {"train": 18, "val": 9, "test": 9}
    bad = runner.invoke(app, ["train", str(store), "--out", str(tmp_path / "r2"), "--split", "seq:01/99"])
    assert bad.exit_code == 1 and "99" in bad.output and "--split" in bad.output
