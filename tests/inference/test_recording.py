"""`predict` over a recording: one estimate per readable scan, unreadable frames skipped and named, rows checked."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
import torch

from _synthetic import write_kitti_sequence
from lidarodom.cli import app
from lidarodom.image import PAPER_SPEC, ImageSpec, row_point_counts
from lidarodom.inference import Predictor
from lidarodom.inference.estimate import VALID_QUALITY, Estimate
from lidarodom.inference.recording import (
    CSV_COLUMNS,
    TRUTH_COLUMNS,
    ElevationBandError,
    PredictionRun,
    check_elevation_band,
    predict_recording,
)
from lidarodom.inference.uncertainty import INVALID_VARIANCE_FACTOR, ModelSigma
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

MEAN, STD = [8.0, 0.0], [4.0, 0.2]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    save_checkpoint(
        Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), MEAN, STD, model.state_dict()), path
    )
    return path


@pytest.fixture
def recording(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=8)
    return tmp_path


def test_one_estimate_per_scan_after_the_first(recording, checkpoint):
    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert run.frames == 8 and len(run.rows) == 7 and run.without_estimate == 1 and not run.skipped
    assert [r[1] for r in run.rows] == list(range(1, 8))  # the frame at t of each transition
    seq, frame, t, v, w, v_sigma, w_sigma, quality, valid = run.rows[0]
    assert seq == "00" and np.isfinite([t, v, w]).all()
    assert np.isnan([v_sigma, w_sigma]).all() and run.sigma_source is None  # no head, no validation RMS: none
    for row, estimate in zip(run.rows, run.estimates):  # quality as the predictor gave it (None until it does)
        assert row[7] == estimate.quality and row[8] is estimate.valid
        assert row[8] is (row[7] is None or row[7] >= VALID_QUALITY)


@pytest.fixture(scope="module")
def sigma_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "sigma": True, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), MEAN, STD, model.state_dict())
    ckpt.metrics = {"val_rms_speed_kmh": 3.0, "val_rms_yaw_degs": 2.0}
    return save_checkpoint(ckpt, tmp_path_factory.mktemp("sigma") / "model.pt")


def test_rows_carry_the_models_sigma_and_the_csv_writes_it(recording, sigma_checkpoint):
    predictor = Predictor.load(sigma_checkpoint)
    run = predict_recording(recording, predictor, check_rows=False)
    assert run.sigma_source == "model" and run.invalid_sigma == 0
    rows = list(csv.DictReader(run.to_csv().splitlines()))
    for row, estimate in zip(rows, run.estimates):
        assert float(row["speed_kmh_sigma"]) == pytest.approx(estimate.speed_sigma * 3.6, abs=1e-4)
        assert float(row["yaw_rate_degs_sigma"]) == pytest.approx(np.degrees(estimate.yaw_rate_sigma), abs=1e-4)


def test_without_a_head_the_csv_sigma_is_the_validation_rms(recording, checkpoint):
    from lidarodom.inference.uncertainty import ModelSigma

    fallback = ModelSigma(3.0 / 3.6, np.radians(2.0), "validation_rms")
    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False, fallback_sigma=fallback)
    rows = list(csv.DictReader(run.to_csv().splitlines()))
    assert run.sigma_source == "validation_rms"
    assert {row["speed_kmh_sigma"] for row in rows} == {"3.0000"} and {r["yaw_rate_degs_sigma"] for r in rows} == {
        "2.0000"
    }


def test_a_non_finite_sigma_is_flagged_counted_and_never_written(recording, sigma_checkpoint, monkeypatch):
    predictor = Predictor.load(sigma_checkpoint)
    real = predictor._run
    monkeypatch.setattr(predictor, "_run", lambda x: real(x) * np.array([1, 1, np.nan, 1], np.float32))
    run = predict_recording(recording, predictor, check_rows=False)
    assert run.invalid_sigma == len(run.rows) == 7
    rows = list(csv.DictReader(run.to_csv().splitlines()))
    assert all(row["speed_kmh_sigma"] == row["yaw_rate_degs_sigma"] == "" for row in rows)


def test_an_unreadable_frame_is_skipped_named_and_never_filled(recording, checkpoint):
    (recording / "dataset" / "sequences" / "00" / "velodyne" / "000003.bin").write_bytes(b"\x00" * 7)  # truncated
    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert len(run.skipped) == 1 and "frame 3" in run.skipped[0] and "000003.bin" in run.skipped[0]
    frames = [r[1] for r in run.rows]
    assert 3 not in frames and 4 not in frames  # 4's predecessor is missing: no estimate, nothing filled
    assert frames == [1, 2, 5, 6, 7]


@pytest.mark.parametrize("content", ["empty", "nan"])
def test_a_scan_without_finite_points_is_skipped_as_build_skips_it(recording, checkpoint, content):
    scan = recording / "dataset" / "sequences" / "00" / "velodyne" / "000003.bin"
    n = scan.stat().st_size // 16
    scan.write_bytes(b"" if content == "empty" else np.full((n, 4), np.nan, np.float32).tobytes())
    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert len(run.skipped) == 1 and run.skipped[0].startswith("00, frame 3: empty scan")
    assert "000003.bin" in run.skipped[0]
    assert [r[1] for r in run.rows] == [1, 2, 5, 6, 7]  # neither pair that touches frame 3


def test_non_finite_points_are_dropped_and_counted(recording, checkpoint):
    scan = recording / "dataset" / "sequences" / "00" / "velodyne" / "000003.bin"
    points = np.fromfile(scan, np.float32).reshape(-1, 4)
    clean = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    bad = points[:100].copy()
    bad[:, 0] = np.inf
    np.concatenate([points, bad]).tofile(scan)  # the same finite points, and 100 with x = inf
    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert run.nonfinite_points == 100 and not run.skipped
    np.testing.assert_allclose([r[3:5] for r in run.rows], [r[3:5] for r in clean.rows], rtol=1e-6)


def test_rows_outside_the_sensor_band_are_refused_naming_them():
    spec = ImageSpec()
    az = np.radians(np.arange(0, 360, 0.5))
    beams = np.radians([-9.0, -7.0, -5.0, -3.0])  # a sensor looking only downwards: rows 0-2 and 7 never lit
    d = np.stack(
        [
            np.cos(beams[:, None]) * np.cos(az),
            np.cos(beams[:, None]) * np.sin(az),
            np.sin(beams[:, None]) * np.ones_like(az),
        ],
        -1,
    ).reshape(-1, 3)
    counts = row_point_counts(d * 10.0, spec=spec)
    assert (counts[[0, 1, 2, 7]] == 0).all() and (counts[[3, 4, 5, 6]] > 0).all()
    with pytest.raises(ElevationBandError, match=r"row 0 \(\+4\.\.\+2 deg\).*row 7"):
        check_elevation_band(counts, spec, where="rec", scans=10)
    check_elevation_band(np.ones(8), spec, where="rec", scans=10)  # a full band passes


def test_predict_cli_writes_the_csv_and_a_plot(recording, checkpoint, tmp_path):
    from typer.testing import CliRunner

    out, plot = tmp_path / "est.csv", tmp_path / "est.png"
    args = [
        "predict",
        str(recording),
        "--model",
        str(checkpoint),
        "--out",
        str(out),
        "--plot",
        str(plot),
        "--no-row-check",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS + TRUTH_COLUMNS and len(rows) == 8 and plot.stat().st_size > 1000
    _assert_valid_matches_quality(list(csv.DictReader(out.read_text().splitlines())))


def _assert_valid_matches_quality(rows: list[dict]) -> None:
    """Every row has ``quality`` (empty or 4 decimals in [0, 1]) and ``valid`` (1 exactly when quality is
    unknown or at least VALID_QUALITY): the one comparison a consumer makes."""
    for row in rows:
        assert row["valid"] in ("0", "1")
        if row["quality"] == "":
            assert row["valid"] == "1"
        else:
            assert 0.0 <= float(row["quality"]) <= 1.0 and len(row["quality"].split(".")[1]) == 4
            assert row["valid"] == ("1" if float(row["quality"]) >= VALID_QUALITY else "0")


def test_the_csv_carries_quality_and_valid_after_the_sigmas():
    before = ("sequence", "frame", "t", "speed_kmh", "yaw_rate_degs", "speed_kmh_sigma", "yaw_rate_degs_sigma")
    assert CSV_COLUMNS[: len(before)] == before and CSV_COLUMNS[len(before) :] == ("quality", "valid")
    run = PredictionRun(fallback_sigma=ModelSigma(1.0, 0.05, "validation_rms"))
    for k, quality in enumerate([0.2, 0.9, None, 0.5]):
        run.add("00", k + 1, Estimate(10.0, 0.1, 0.1 * (k + 1), 0.0, 0.1, quality=quality))
    rows = list(csv.DictReader(run.to_csv().splitlines()))
    assert [(r["quality"], r["valid"]) for r in rows] == [("0.2000", "0"), ("0.9000", "1"), ("", "1"), ("0.5000", "1")]
    assert {r["speed_kmh_sigma"] for r in rows} == {"3.6000"}  # the CSV's sigma is the estimate's; valid says the rest
    _assert_valid_matches_quality(rows)
    assert [kept["frame"] for kept in rows if kept["valid"] == "1"] == ["2", "3", "4"]


def test_the_filter_weighs_an_invalid_estimate_by_its_inflated_sigma():
    run = PredictionRun(fallback_sigma=ModelSigma(1.0, 0.05, "validation_rms"))
    run.add("00", 1, Estimate(10.0, 0.0, 0.1, 0.0, 0.1, quality=0.9))
    run.add("00", 2, Estimate(30.0, 0.5, 0.2, 0.0, 0.1, quality=0.2))  # an outlier the flag says to skip
    run.add("00", 3, Estimate(10.0, 0.0, 0.3, 0.0, 0.1))
    sigmas = run._weighted_rows()[3]
    np.testing.assert_allclose(sigmas[1] ** 2, np.array([1.0, 0.05**2]) * INVALID_VARIANCE_FACTOR)
    np.testing.assert_allclose(sigmas[[0, 2]], [[1.0, 0.05], [1.0, 0.05]])
    run.apply_filter()
    assert abs(run.filtered[1, 0] - 36.0) < 0.1  # km/h: the invalid 108 km/h barely moves it


def test_predict_cli_names_a_missing_model(recording, tmp_path):
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, ["predict", str(recording), "--model", str(tmp_path / "nope.pt")])
    assert result.exit_code == 1 and "--model" in result.output and "nope.pt" in result.output


def test_a_store_is_read_as_images_and_another_spec_is_refused_naming_both(checkpoint, tmp_path):
    from _synthetic_store import make_synthetic_store
    from lidarodom.data.dataset import SpecMismatchError

    store = make_synthetic_store(tmp_path / "st", n_train=12, n_test=6)
    run = predict_recording(store, Predictor.load(checkpoint))
    assert len(run.rows) == (12 - 1) + (6 - 1) and run.without_estimate == 2  # each sequence's first frame
    other = make_synthetic_store(
        tmp_path / "s16", spec=ImageSpec(name="vlp16_rows", elevation_top_deg=16.0, n_rows=16), n_train=6, n_test=4
    )
    with pytest.raises(SpecMismatchError, match="'paper'.*'vlp16_rows'"):
        predict_recording(other, Predictor.load(checkpoint))


def test_predict_cli_filter_adds_the_causal_columns_and_needs_a_sigma(
    recording, checkpoint, sigma_checkpoint, tmp_path
):
    from typer.testing import CliRunner

    from lidarodom.inference.recording import FILTERED_COLUMNS

    out = tmp_path / "est.csv"
    base = ["predict", str(recording), "--out", str(out), "--no-row-check", "--filter"]
    result = CliRunner().invoke(app, [*base, "--model", str(sigma_checkpoint)])
    assert result.exit_code == 0, result.output
    with out.open() as fh:
        header, *rows = list(csv.reader(fh))
    assert tuple(header) == CSV_COLUMNS + FILTERED_COLUMNS + TRUTH_COLUMNS and len(rows) == 7
    values = _numbers(header, rows, ("speed_kmh", "yaw_rate_degs") + FILTERED_COLUMNS)
    assert values[0, 2:] == pytest.approx(values[0, :2], abs=1e-4)  # a start takes the estimate as it is
    assert np.isfinite(values[:, 2:]).all()
    _assert_valid_matches_quality([dict(zip(header, r)) for r in rows])
    refused = CliRunner().invoke(app, [*base, "--force", "--model", str(checkpoint)])
    assert refused.exit_code != 0 and "--filter" in refused.output
    plain = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)  # no sigma anywhere
    with pytest.raises(ValueError, match="none has one"):
        plain.apply_filter()  # refused, never a column of NaN
    given = CliRunner().invoke(
        app, [*base, "--force", "--model", str(checkpoint), "--sigma-speed-kmh", "2", "--sigma-yaw-degs", "1"]
    )
    assert given.exit_code == 0, given.output


def test_predict_cli_smooth_adds_the_offline_columns_after_the_filtered_ones(recording, sigma_checkpoint, tmp_path):
    from typer.testing import CliRunner

    from lidarodom.inference.recording import FILTERED_COLUMNS, SMOOTHED_COLUMNS

    out = tmp_path / "est.csv"
    base = ["predict", str(recording), "--out", str(out), "--no-row-check", "--model", str(sigma_checkpoint)]
    result = CliRunner().invoke(app, [*base, "--filter", "--smooth"])
    assert result.exit_code == 0, result.output
    with out.open() as fh:
        header, *rows = list(csv.reader(fh))
    assert tuple(header) == CSV_COLUMNS + FILTERED_COLUMNS + SMOOTHED_COLUMNS + TRUTH_COLUMNS and len(rows) == 7
    values = _numbers(header, rows, FILTERED_COLUMNS + SMOOTHED_COLUMNS)
    assert np.isfinite(values[:, 2:]).all()
    assert not np.allclose(values[:-1, 2:], values[:-1, :2])  # earlier rows also hear the later scans
    alone = CliRunner().invoke(app, [*base, "--smooth", "--force"])
    assert alone.exit_code == 0, alone.output
    with out.open() as fh:
        header, *again = list(csv.reader(fh))
    assert tuple(header) == CSV_COLUMNS + SMOOTHED_COLUMNS + TRUTH_COLUMNS
    assert [r[len(CSV_COLUMNS) :] for r in again] == [r[len(CSV_COLUMNS) + 2 :] for r in rows]  # with or without


def _numbers(header: list[str], rows: list[list[str]], columns: tuple[str, ...]) -> np.ndarray:
    """The named columns of a CSV's rows as floats."""
    index = [header.index(c) for c in columns]
    return np.array([[float(r[i]) for i in index] for r in rows])


def _small_run() -> PredictionRun:
    run = PredictionRun(fallback_sigma=ModelSigma(1.0, 0.05, "validation_rms"))
    for k in range(3):
        run.add("00", k + 1, Estimate(10.0, 0.1, 0.1 * (k + 1), 0.0, 0.1, quality=0.9))
    return run


def test_write_csv_takes_a_text_stream_as_well_as_a_path(tmp_path):
    run, stream = _small_run(), io.StringIO()
    assert run.write_csv(stream) is None and stream.getvalue() == run.to_csv()
    assert run.write_csv(tmp_path / "e.csv") == tmp_path / "e.csv"
    assert (tmp_path / "e.csv").read_text() == run.to_csv()


def test_an_estimates_csv_of_the_release_before_reads_with_todays_names(tmp_path):
    from lidarodom.inference.recording import read_estimates_csv

    old = tmp_path / "old.csv"
    old.write_text(
        "sequence,frame,t,speed_kmh,yaw_rate_degs,speed_sigma_kmh,yaw_rate_sigma_degs,quality,valid\n"
        "00,1,0.100000,36.0000,5.7296,3.6000,2.8648,0.9000,1\n"
    )
    (row,) = read_estimates_csv(old)
    assert row["speed_kmh_sigma"] == "3.6000" and row["yaw_rate_degs_sigma"] == "2.8648"
    rows = read_estimates_csv(io.StringIO(_small_run().to_csv()))  # an open stream reads too
    assert [r["frame"] for r in rows] == ["1", "2", "3"] and rows[0]["speed_kmh_sigma"] == "3.6000"


def test_the_truth_is_read_apart_and_a_recording_without_it_has_none(recording, checkpoint, tmp_path):
    import shutil

    run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert run.truth is not None and run.truth.shape == (7, 2) and not run.warnings
    from _synthetic import expected_pose_labels

    speed, yaw_rate = expected_pose_labels(0.1, 10.0, 0.2)  # write_kitti_sequence's drive
    np.testing.assert_allclose(run.truth, [[speed * 3.6, np.degrees(yaw_rate)]] * 7, atol=1e-4)  # poses in text
    bare = tmp_path / "bare"
    shutil.copytree(recording, bare)
    shutil.rmtree(bare / "dataset" / "poses")
    none = predict_recording(bare, Predictor.load(checkpoint), check_rows=False)
    assert none.truth is None and "poses" in none.why_no_truth and not none.warnings and len(none.rows) == 7
    assert "speed_kmh_true" not in none.to_csv().splitlines()[0]


def test_a_failure_reading_the_truth_other_than_its_absence_is_a_logged_warning(
    recording, checkpoint, monkeypatch, caplog
):
    import lidarodom.sources as sources

    real = sources.open_source

    def broken(path, fmt="auto", *, truth=True, **opts):
        if truth:
            raise OSError(f"{path}/dataset/poses/00.txt: Input/output error")
        return real(path, fmt, truth=truth, **opts)

    monkeypatch.setattr(sources, "open_source", broken)
    with caplog.at_level("WARNING", logger="lidarodom.inference.recording_truth"):
        run = predict_recording(recording, Predictor.load(checkpoint), check_rows=False)
    assert run.truth is None and len(run.rows) == 7  # the estimates stand
    assert len(run.warnings) == 1 and "ground truth not read (OSError" in run.warnings[0]
    assert any("Input/output error" in r.getMessage() for r in caplog.records)


def test_a_store_is_selected_like_a_recording_and_its_labels_are_the_truth(checkpoint, tmp_path):
    from _synthetic_store import make_synthetic_store
    from lidarodom.data.store import open_store
    from lidarodom.sources.selection import Selection

    path = make_synthetic_store(tmp_path / "st", n_train=12, n_test=6)
    store = open_store(path)
    name = store.label(store.sequences[0])
    run = predict_recording(path, Predictor.load(checkpoint), selection=Selection(sequence=name, n_scans=5, jump=2))
    frames = store.sequences[0].frames
    assert [r[1] for r in run.rows] == [int(f) for f in frames[3:7]] and {r[0] for r in run.rows} == {name}
    np.testing.assert_allclose(run.truth, store.sequences[0].labels[3:7] * [3.6, np.degrees(1.0)], rtol=1e-9)
