"""``export_checkpoint``: every check before the first write, so a failed export leaves neither graph."""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("onnxruntime", reason="the export tests need the 'onnx' extra")

from lidarodom.export import CalibrationError, ExportMismatch, export_checkpoint, read_onnx_info
from lidarodom.export import checkpoint_export as module
from lidarodom.image import ImageSpec
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16}
    model = create_model("odonet", **kwargs)
    path = tmp_path_factory.mktemp("ckpt") / "m.pt"
    spec = ImageSpec().model_dump(mode="json")
    return save_checkpoint(Checkpoint("odonet", kwargs, spec, [8.0, 0.0], [3.0, 0.2], model.state_dict()), path)


@pytest.mark.slow
def test_writes_both_graphs_and_reports_them(ckpt, tmp_path):
    report = export_checkpoint(ckpt, tmp_path / "m.onnx", tmp_path / "q.onnx", n_calibration=4)
    assert report.written == (tmp_path / "m.onnx", tmp_path / "q.onnx") and report.n_pairs == 4
    assert report.fp32["max_rel"] <= module.FP32_TOLERANCE and report.int8 is not None
    assert report.fp32_sigma_gap is None  # no sigma head
    assert read_onnx_info(tmp_path / "q.onnx")["precision"] == "int8"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx", "q.onnx"]  # no temporary left


def test_no_calibration_pair_is_refused(ckpt, tmp_path):
    with pytest.raises(ValueError, match="n_calibration 0"):
        export_checkpoint(ckpt, tmp_path / "m.onnx", n_calibration=0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("make", ["missing", "recording"])
def test_a_calibration_path_that_is_no_store_is_refused_before_writing(ckpt, tmp_path, make):
    calibration = tmp_path / "calib"
    if make == "recording":
        (calibration / "dataset" / "sequences").mkdir(parents=True)
    with pytest.raises(CalibrationError, match=r"calib: .*lidarodom build"):
        export_checkpoint(ckpt, tmp_path / "m.onnx", tmp_path / "q.onnx", calibration=calibration, n_calibration=2)
    assert not (tmp_path / "m.onnx").exists() and not (tmp_path / "q.onnx").exists()


def test_a_failed_quantisation_leaves_neither_graph(ckpt, tmp_path, monkeypatch):
    def broken(*_args, **_kwargs):
        raise ValueError("quantisation failed")

    monkeypatch.setattr(module, "quantize_int8", broken)
    with pytest.raises(ValueError, match="quantisation failed"):
        export_checkpoint(ckpt, tmp_path / "m.onnx", tmp_path / "q.onnx", n_calibration=2)
    assert list(tmp_path.iterdir()) == []


def test_a_graph_off_pytorch_is_not_written(ckpt, tmp_path, monkeypatch):
    monkeypatch.setattr(module, "FP32_TOLERANCE", -1.0)  # any difference is too much
    with pytest.raises(ExportMismatch, match="nothing written"):
        export_checkpoint(ckpt, tmp_path / "m.onnx", n_calibration=2)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_second_write_removes_the_first(ckpt, tmp_path, monkeypatch):
    real = module.atomic_write_bytes

    def write(path, data):
        if path.name == "q.onnx":
            raise OSError(f"{path}: disk full")
        return real(path, data)

    monkeypatch.setattr(module, "atomic_write_bytes", write)
    with pytest.raises(OSError, match="disk full"):
        export_checkpoint(ckpt, tmp_path / "m.onnx", tmp_path / "q.onnx", n_calibration=2)
    assert list(tmp_path.iterdir()) == []
