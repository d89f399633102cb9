"""What moved out of the command line into the library: the live session, the export chain, the disk estimates."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lidarodom.sim.disk import DiskSpaceError, kitti_disk_need, store_disk_need


def _sim(n_frames: int, points: int, imu_rows: int = 0) -> SimpleNamespace:
    drive = SimpleNamespace(
        config=SimpleNamespace(n_frames=n_frames),
        sensor=SimpleNamespace(points_per_revolution=points),
        instruments=SimpleNamespace(t=np.zeros(imu_rows)),
    )
    return SimpleNamespace(drives=[drive], n_frames=n_frames)


def test_the_disk_needs_are_the_bytes_each_layout_writes(tmp_path: Path) -> None:
    kitti = kitti_disk_need(_sim(10, 1000), tmp_path / "new" / "sim", pcap=False)
    assert kitti.need == 10 * 1000 * 16 and kitti.free > 0  # float32 x, y, z, intensity per return
    assert kitti_disk_need(_sim(10, 1000), tmp_path, pcap=True).need == int(10 * 1000 * 16 * 1.6)
    spec = SimpleNamespace(shape=(8, 300))
    store = store_disk_need(_sim(10, 1000, imu_rows=100), tmp_path / "st", spec=spec, image_dtype="float16")
    assert store.need == 10 * 8 * 300 * 2 + 100 * 50
    assert store.describe().startswith("about 0 MB will be written into the store")


def test_a_run_that_cannot_fit_is_refused_naming_the_folder(tmp_path: Path) -> None:
    need = kitti_disk_need(_sim(10**6, 10**6), tmp_path / "sim", pcap=False)
    with pytest.raises(DiskSpaceError, match=r"sim: needs about 16000\.0 GB but only .* GB are free; stream"):
        need.check()
    kitti_disk_need(_sim(1, 10), tmp_path / "sim", pcap=False).check()  # fits: nothing raised


@pytest.fixture(scope="module")
def paper_model(tmp_path_factory):
    pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.models import create_model

    torch.manual_seed(0)
    return create_model("paper"), PAPER_SPEC


def test_export_model_checks_against_pytorch_and_leaves_a_training_model_training(paper_model) -> None:
    from lidarodom.export import export_model, onnx_session, run_onnx, synthetic_pairs

    model, spec = paper_model
    model.train()
    graphs = export_model(model, spec=spec, target_mean=[8.0, 0.0], target_std=[4.0, 0.2], int8=True, n_calibration=4)
    assert model.training and graphs.graph is graphs.int8 and graphs.report.n_pairs == 4
    assert graphs.report.fp32["max_rel"] < 1e-4 and graphs.report.int8 is not None
    pairs = synthetic_pairs(spec, 2, seed=5)
    model.eval()
    import torch

    with torch.inference_mode():
        want = model(torch.from_numpy(pairs)).numpy()
    np.testing.assert_allclose(run_onnx(onnx_session(graphs.fp32), pairs), want, rtol=1e-4, atol=1e-5)


def test_export_model_refuses_a_graph_that_differs_from_pytorch(paper_model, monkeypatch) -> None:
    import lidarodom.export.checkpoint_export as chain

    model, spec = paper_model
    monkeypatch.setattr(chain, "run_onnx", lambda _session, pairs: np.zeros((len(pairs), 2), np.float32) + 9)
    with pytest.raises(chain.ExportMismatch, match=r"^best\.pt: ONNX Runtime differs from PyTorch"):
        chain.export_model(model, spec=spec, target_mean=[8, 0], target_std=[4, 0.2], n_calibration=2, where="best.pt")


def test_a_live_session_reports_through_its_callback_and_writes_the_summary(paper_model, tmp_path, capsys) -> None:
    pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")
    from lidarodom.export import export_onnx
    from lidarodom.live.session import LiveConfig, LiveSession

    model, spec = paper_model
    onnx = tmp_path / "paper.onnx"
    export_onnx(model.eval(), onnx, spec=spec, target_mean=[8.0, 0.0], target_std=[4.0, 0.2], model_name="paper")
    config = LiveConfig(
        model=onnx, host="127.0.0.1", port=0, duration_s=0.3, out=tmp_path / "e.jsonl", summary=tmp_path / "s.json"
    )
    lines: list[tuple[str, str]] = []
    result = LiveSession(config).run(report=lambda level, line: lines.append((level, line)))
    assert capsys.readouterr() == ("", "")  # the library prints nothing
    assert lines[0][0] == "info" and lines[0][1].startswith("listening on 127.0.0.1:")
    assert result.error is None and result.counters["packets"]["received"] == 0
    assert json.loads((tmp_path / "s.json").read_text()) == result.counters
    assert (tmp_path / "e.jsonl").read_text() == ""


def test_a_simulation_shows_its_planning_line_then_its_summary(monkeypatch) -> None:
    from lidarodom.sim import request as R

    monkeypatch.setattr(R, "drive_table", lambda sim, elapsed_s: ([("00",)], f"total: {elapsed_s:.1f} s"))
    request = R.SimRequest(out=Path("sim"), preset="tiny", seed=3)
    line = R.planning_line(request, SimpleNamespace(sensor="vlp16"))
    assert line == "planning the town and the drives (preset tiny, seed 3, vlp16) ..."
    sim = SimpleNamespace(n_frames=100)
    table, totals, preview, done = R.summary_lines(sim, 2.0, Path("sim"), preview=Path("sim") / "preview.png")
    assert table == {"title": "simulated drives", "headers": R.DRIVE_HEADERS, "rows": [("00",)]}
    assert (totals, preview) == ("total: 2.0 s", f"preview: {Path('sim') / 'preview.png'}")
    assert done == "done: sim  (100 frames in 2.0 s, 50 frames/s)"
    assert R.summary_lines(sim, 2.0, Path("st"))[2] is None  # no --preview: no line
