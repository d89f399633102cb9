"""End to end: evaluate a checkpoint on a simulated store and on real KITTI scans."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lidarodom.data.build import build_store
from lidarodom.evaluation import evaluate
from lidarodom.image import PAPER_SPEC
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint
from lidarodom.sources import open_source

PNG = b"\x89PNG\r\n\x1a\n"


def _random_checkpoint(path, *, mean=(8.0, 0.0), std=(3.0, 0.2), sigma=False):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 32, "sigma": sigma}
    model = create_model("odonet", **kwargs)
    ckpt = Checkpoint(
        model_name="odonet",
        model_kwargs=kwargs,
        spec=PAPER_SPEC.model_dump(mode="json"),
        target_mean=list(mean),
        target_std=list(std),
        model_state=model.state_dict(),
    )
    return save_checkpoint(ckpt, path)


@pytest.fixture(scope="module")
def sim_store(tmp_path_factory):
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    root = tmp_path_factory.mktemp("sim")
    write_kitti_dataset(Simulation(make_preset("tiny", seed=3)), root / "drive")
    build_store(open_source(root / "drive"), root / "store", workers=1)
    return root / "store"


@pytest.mark.slow
def test_report_is_complete_and_consistent(sim_store, tmp_path):
    ckpt = _random_checkpoint(tmp_path / "model.pt")
    result = evaluate(ckpt, sim_store, tmp_path / "report", baselines=["constant", "zero"])
    out = result.out_dir
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["speed_kmh_rms"] == pytest.approx(result.speed_kmh_rms) and metrics["yaw_rate_degs_rms"] > 0
    assert set(metrics["models"]) == {"network", "constant", "zero"}
    assert set(metrics["sequences"]) == {"01"}  # the test drive only, by default
    for model in metrics["models"].values():
        for group in ("per_sequence", "per_area", "per_speed_band", "per_speed_bin"):
            assert model[group], group
        assert set(model["overall"]["speed_kmh"]) >= {"rms", "mae", "bias", "p95", "max"}
    rows = (out / "predictions.csv").read_text().splitlines()
    assert rows[0].startswith(
        "sequence,frame,t,area,speed_kmh_true,speed_kmh_pred,yaw_rate_degs_true,yaw_rate_degs_pred"
    )
    assert len(rows) - 1 == metrics["n_transitions"]
    table = np.genfromtxt(out / "predictions.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert np.all((table["quality"] >= 0) & (table["quality"] <= 1))
    assert np.array_equal(table["valid"], (table["quality"] >= 0.5).astype(int))  # one comparison drops the rest
    assert metrics["quality"]["valid_share"] == pytest.approx(np.mean(table["valid"]))
    assert "Quality and the valid flag" in (out / "report.md").read_text()
    zero = np.genfromtxt(out / "predictions_zero.csv", delimiter=",", names=True, dtype=None, encoding=None)
    truth = zero["speed_kmh_true"]
    assert metrics["models"]["zero"]["overall"]["speed_kmh"]["rms"] == pytest.approx(
        np.sqrt(np.mean(truth**2)), rel=1e-3
    )
    pngs = sorted(out.glob("*.png"))
    assert {p.name for p in pngs} >= {
        "speed_01.png",
        "yaw_rate_01.png",
        "trajectory_01.png",
        "error_histograms.png",
        "scatter.png",
    }
    assert all(p.read_bytes()[:8] == PNG for p in pngs)
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(pngs) and "Per area" in html
    assert "speed RMS" in (out / "report.md").read_text()
    # the previous ground truth as the estimate trails the truth by exactly one scan period
    for signal in ("speed", "yaw_rate"):
        assert metrics["lag"]["constant"][signal]["lag_s"] == pytest.approx(0.1, abs=1e-9)
        assert metrics["lag"]["constant"][signal]["rms_at_lag"] < 1e-6
    assert set(metrics["lag"]) == set(metrics["models"]) and "Lag behind the truth" in html


@pytest.mark.slow
def test_a_sigma_head_is_reported_calibrated_plotted_and_written(sim_store, tmp_path):
    ckpt = _random_checkpoint(tmp_path / "model.pt", sigma=True)
    out = evaluate(ckpt, sim_store, tmp_path / "report", baselines=["zero"]).out_dir
    metrics = json.loads((out / "metrics.json").read_text())
    overall = metrics["calibration"]["overall"]
    for key in ("speed_kmh", "yaw_rate_degs"):
        stats = overall[key]
        assert 0.0 <= stats["within_1sigma"] <= stats["within_2sigma"] <= 1.0 and np.isfinite(stats["nll"])
        assert stats["n"] == metrics["n_transitions"] and len(stats["reliability"]) == 20
    assert set(metrics["calibration"]["per_sequence"]) == set(metrics["sequences"])
    rows = np.genfromtxt(out / "predictions.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert (rows["speed_kmh_sigma"] > 0).all() and (rows["yaw_rate_degs_sigma"] > 0).all()
    assert overall["speed_kmh"]["mean_sigma"] == pytest.approx(rows["speed_kmh_sigma"].mean(), rel=1e-3)
    assert (out / "reliability.png").read_bytes()[:8] == PNG
    assert "Calibration of the network's sigma" in (out / "report.md").read_text()
    # per 20 km/h bin of true speed: every transition in one bin, the network's sigma covering its errors
    bins = metrics["models"]["network"]["per_speed_bin"]
    assert sum(b["n"] for b in bins.values()) == metrics["n_transitions"]
    for b in bins.values():
        assert b["range_kmh"][1] - b["range_kmh"][0] == 20.0 and np.isfinite(b["yaw_rate_degs"]["bias"])
        assert 0.0 <= b["speed_kmh"]["within_1sigma"] <= b["speed_kmh"]["within_2sigma"] <= 1.0
    assert "within_1sigma" not in next(iter(metrics["models"]["zero"]["per_speed_bin"].values()))["speed_kmh"]
    md = (out / "report.md").read_text()
    assert "## Per speed bin (true speed" in md and f"| network | {next(iter(bins))} |" in md
    assert "| network | B (town area B) (unseen) |" in md and metrics["area_names"] == {"B": "town area B"}
    # with sigmas come the causal filter and the offline smoother
    assert set(metrics["models"]) == {"network", "filtered", "smoothed", "zero"}
    assert "| filtered (the network + the causal filter) |" in (out / "report.md").read_text()
    assert "| smoothed (the network + the offline smoother, uses later scans) |" in (out / "report.md").read_text()
    filtered = np.genfromtxt(out / "predictions_filtered.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(filtered) == len(rows) and not np.allclose(filtered["speed_kmh_pred"], rows["speed_kmh_pred"])
    assert filtered["speed_kmh_pred"][0] == pytest.approx(rows["speed_kmh_pred"][0])  # the start is the estimate
    smoothed = np.genfromtxt(out / "predictions_smoothed.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(smoothed) == len(rows) and np.isfinite(smoothed["yaw_rate_degs_pred"]).all()
    assert not np.allclose(smoothed["speed_kmh_pred"][:-1], filtered["speed_kmh_pred"][:-1])  # later scans count
    assert set(metrics["lag"]) == set(metrics["models"])
    unfiltered = evaluate(ckpt, sim_store, tmp_path / "unfiltered", baselines=[], filtered=False)
    assert set(unfiltered.metrics["models"]) == {"network"}
    plain = evaluate(_random_checkpoint(tmp_path / "plain.pt"), sim_store, tmp_path / "plain", baselines=[])
    assert "calibration" not in plain.metrics and not (plain.out_dir / "reliability.png").exists()
    assert set(plain.metrics["models"]) == {"network"}  # no sigma, nothing to weigh the estimates by
    assert "speed_kmh_sigma" not in (plain.out_dir / "predictions.csv").read_text().splitlines()[0]


@pytest.mark.slow
def test_evaluate_on_real_kitti_with_kiss_icp(kitti_mini, tmp_path):
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed")
    ckpt = _random_checkpoint(tmp_path / "model.pt", mean=(8.0, 0.0))
    seq05 = kitti_mini / "dataset" / "sequences" / "05"
    result = evaluate(ckpt, seq05, tmp_path / "report", baselines=["kiss-icp", "constant"])
    m = result.metrics["models"]
    assert result.metrics["n_transitions"] == 9
    assert m["kiss-icp"]["overall"]["speed_kmh"]["rms"] < 2.0  # KISS-ICP on real scans: near the truth
    assert m["kiss-icp"]["ms_per_frame"] > 0
    assert (tmp_path / "report" / "store" / "store.json").is_file()  # converted on the fly, kept for reuse


def test_evaluate_rejects_a_store_of_another_spec(sim_store, tmp_path):
    from lidarodom.data.dataset import SpecMismatchError

    torch.manual_seed(0)
    kwargs = {"input_shape": (2, 16, 300), "width": 8, "fc": 32}
    model = create_model("odonet", **kwargs)
    from lidarodom.image import get_spec

    ckpt = Checkpoint(
        model_name="odonet",
        model_kwargs=kwargs,
        spec=get_spec("vlp16_rows").model_dump(mode="json"),
        target_mean=[8.0, 0.0],
        target_std=[3.0, 0.2],
        model_state=model.state_dict(),
    )
    path = save_checkpoint(ckpt, tmp_path / "wide.pt")
    with pytest.raises(SpecMismatchError, match="vlp16_rows"):
        evaluate(path, sim_store, tmp_path / "r")


@pytest.mark.slow
def test_a_sensor_that_leaves_a_row_empty_is_refused_naming_the_row(tmp_path):
    """A Puck Hi-Res (-10..+10 deg) never reaches the paper spec's last row (-10..-12 deg)."""
    from _synthetic_store import synthetic_drive
    from lidarodom.data.store_writer import StoreWriter
    from lidarodom.inference.recording import ElevationBandError

    images, times, labels = synthetic_drive(80, PAPER_SPEC, 0)
    images[:, 7, :] = 1.0  # no return in row 7: every pixel at r_max
    with StoreWriter(tmp_path / "s", spec=PAPER_SPEC) as writer:
        seq = writer.sequence("k0", {"name": "puck", "role": "test", "path": "puck", "format": "synthetic"})
        seq.append(images, times, np.arange(80), np.full(80, "A"))
        seq.commit(labels, label_source="synthetic")
    ckpt = _random_checkpoint(tmp_path / "model.pt")
    with pytest.raises(ElevationBandError, match=r"sequence puck: no point in row 7 \(-10..-12 deg\)"):
        evaluate(ckpt, tmp_path / "s", tmp_path / "report", baselines=[])
    assert not (tmp_path / "report").exists()  # nothing half-written
    result = evaluate(ckpt, tmp_path / "s", tmp_path / "report", baselines=[], row_check=False)
    assert result.metrics["n_transitions"] == 79
    from lidarodom.inference import Predictor
    from lidarodom.inference.recording import predict_recording

    with pytest.raises(ElevationBandError, match="sequence puck: no point in row 7"):  # predict on the store too
        predict_recording(tmp_path / "s", Predictor.from_checkpoint(ckpt))
    assert len(predict_recording(tmp_path / "s", Predictor.from_checkpoint(ckpt), check_rows=False).rows) == 79


def _frames(report) -> list[tuple[str, int]]:
    import csv

    with (report / "predictions.csv").open() as fh:
        return [(row["sequence"], int(row["frame"])) for row in csv.DictReader(fh)]


def test_a_selection_of_a_store_evaluates_the_pairs_within_those_scans(sim_store, tmp_path):
    from lidarodom.data.store import open_store
    from lidarodom.sources.selection import Selection

    ckpt = _random_checkpoint(tmp_path / "model.pt")
    result = evaluate(
        ckpt, sim_store, tmp_path / "r", baselines=[], selection=Selection(sequence="01", n_scans=5, jump=2)
    )
    (seq,) = [s for s in open_store(sim_store).sequences if s.name == "01"]
    assert _frames(result.out_dir) == [("01", int(f)) for f in seq.frames[3:7]]
    assert result.metrics["n_transitions"] == 4 and result.metrics["evaluated_on"].startswith("the selected scans")


def test_evaluate_cli_n_scans_after_a_jump_of_a_recording(tmp_path):
    from typer.testing import CliRunner

    from _synthetic import write_kitti_sequence
    from lidarodom.cli import app

    write_kitti_sequence(tmp_path / "rec", "00", n=10)
    write_kitti_sequence(tmp_path / "rec", "01", n=6)
    ckpt = _random_checkpoint(tmp_path / "model.pt")
    args = ["evaluate", str(ckpt), str(tmp_path / "rec"), "--out", str(tmp_path / "r"), "--baseline", ""]
    result = CliRunner().invoke(app, [*args, "--no-row-check", "--sequence", "00", "--n-scans", "5", "--jump", "2"])
    assert result.exit_code == 0, result.output
    assert _frames(tmp_path / "r") == [("00", 3), ("00", 4), ("00", 5), ("00", 6)]
    past = CliRunner().invoke(app, [*args, "--force", "--no-row-check", "--jump", "6"])
    assert past.exit_code == 1 and "sequence 01: jump 6 skips past the end: it has 6 scan(s)" in past.output


def test_the_metrics_of_the_release_before_read_with_todays_names(tmp_path):
    from lidarodom.evaluation.run import read_metrics

    old = {"speed_rms_kmh": 1.5, "yaw_rate_rms_degs": 0.9, "quality": {"valid_speed_rms_kmh": 1.2}, "n_transitions": 3}
    (tmp_path / "metrics.json").write_text(json.dumps(old))
    metrics = read_metrics(tmp_path / "metrics.json")
    assert metrics == {
        "speed_kmh_rms": 1.5,
        "yaw_rate_degs_rms": 0.9,
        "quality": {"speed_kmh_rms_valid": 1.2},
        "n_transitions": 3,
    }


def test_the_old_headline_properties_still_read_with_a_deprecation_warning(tmp_path):
    from lidarodom.evaluation.run import EvaluationResult

    result = EvaluationResult(tmp_path, {"speed_kmh_rms": 1.5, "yaw_rate_degs_rms": 0.9})
    assert (result.speed_kmh_rms, result.yaw_rate_degs_rms) == (1.5, 0.9)
    with pytest.warns(DeprecationWarning, match="speed_kmh_rms"):
        assert result.speed_rms_kmh == 1.5
    with pytest.warns(DeprecationWarning, match="yaw_rate_degs_rms"):
        assert result.yaw_rate_rms_degs == 0.9
