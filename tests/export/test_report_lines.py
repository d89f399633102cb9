"""What ``lidarodom export`` shows of an export, as plain lines: a known answer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lidarodom.export.checkpoint_export import ExportReport, report_lines


def test_each_graph_written_and_how_close_it_is() -> None:
    int8 = {"rms": (1 / 3.6, np.radians(2.0)), "rel_rms": (0.01, 0.02)}
    report = ExportReport("odonet", "paper", 64, {"max_rel": 2e-5}, None, int8=int8, int8_sigma_gap=0.05)
    assert report_lines(report, Path("m.onnx"), Path("m.int8.onnx")) == [
        "wrote m.onnx  ·  odonet for spec 'paper'  ·  ONNX vs PyTorch: max relative difference 2.0e-05",
        "wrote m.int8.onnx  ·  int8 vs fp32 on 64 calibration pairs: RMS 1.000 km/h (1.00% of the label std), "
        "2.000 deg/s (2.00%), sigma within 5.0%",
    ]
