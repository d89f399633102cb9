"""Fixtures for the live tests: a random-weight paper network, its ONNX graph, a simulated VLP-16 drive."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the packet encoder beside this file

from live_helpers import TARGET_MEAN, TARGET_STD, make_predictor
from vlp16_packets import drive_packets


@pytest.fixture
def predictor():
    return make_predictor("torch")


@pytest.fixture(scope="session")
def drive() -> list[tuple[float, bytes]]:
    """~6 revolutions (0.6 s) at 10 m/s, 10 Hz: (send time, payload)."""
    return drive_packets(6.2)


@pytest.fixture(scope="session")
def onnx_model(tmp_path_factory) -> Path:
    """The random-weight paper network exported to ONNX (fp32)."""
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    import torch

    from lidarodom.export import export_onnx
    from lidarodom.image import PAPER_SPEC
    from lidarodom.models import create_model

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "paper.onnx"
    export_onnx(
        create_model("paper"), path, spec=PAPER_SPEC, target_mean=TARGET_MEAN, target_std=TARGET_STD, model_name="paper"
    )
    return path
