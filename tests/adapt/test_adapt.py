"""``lidarodom adapt`` end to end on a tiny simulated recording: no ground truth read, a checkpoint
every command takes, refusals, a continued run, and the sigma fitted on teacher residuals."""

from __future__ import annotations

import contextlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from lidarodom.adapt import AdaptConfig, AdaptError, adapt
from lidarodom.adapt.calibrate import fit_scale_with_noise, within_sigma
from lidarodom.adapt.config import MIN_RECORDING_PAIRS

TINY = AdaptConfig(rehearsal_frames=60, validation_frames=40, anchors=[1.0, 0.1])

_OPENED: list[str] = []
_RECORDING = [False]


def _audit(event: str, args: tuple) -> None:
    if _RECORDING[0] and event == "open" and args and isinstance(args[0], (str, bytes, Path)):
        _OPENED.append(str(args[0]))


sys.addaudithook(_audit)  # hooks cannot be removed: it records only inside opened_files()


@contextlib.contextmanager
def opened_files():
    _OPENED.clear()
    _RECORDING[0] = True
    try:
        yield _OPENED
    finally:
        _RECORDING[0] = False


def _truth_files(root: Path) -> list[Path]:
    return sorted([*root.rglob("poses/*.txt"), *root.rglob("poses.txt"), *root.rglob("imu.csv")])


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """The `tiny` preset's drive 01 written as KITTI files, with its poses and IMU (40 scans of a VLP-16)."""
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    pytest.importorskip("kiss_icp", reason="the teacher needs the [baseline] extra")
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    out = tmp_path_factory.mktemp("tiny") / "rec"
    cfg = make_preset("tiny", seed=5)
    drives = [d for d in cfg.drives if d.sequence == "01"]
    write_kitti_dataset(Simulation(cfg.model_copy(update={"drives": drives})), out)
    assert _truth_files(out), "the fixture must have ground truth for the test to mean anything"
    return out


@pytest.fixture(scope="module")
def adapted(recording, tmp_path_factory):
    """One adaptation of the recording, every file it opened recorded."""
    run = tmp_path_factory.mktemp("adapt") / "run"
    with opened_files() as opened:
        result = adapt([recording], run, config=TINY)
    return result, list(opened)


@pytest.mark.slow
def test_adapt_never_opens_the_ground_truth_of_a_recording_that_has_it(recording, adapted):
    result, opened = adapted
    truth = {str(p) for p in _truth_files(recording)}
    assert any(str(recording) in p for p in opened), "the audit hook saw the recording's files"
    assert not truth & {str(Path(p)) for p in opened}
    assert "never read" in (result.run_dir / "adapt_report.md").read_text()


@pytest.mark.slow
def test_adapt_writes_a_checkpoint_predict_evaluate_and_export_take(recording, adapted, tmp_path):
    from lidarodom.inference.predictor import Predictor
    from lidarodom.inference.recording import predict_recording
    from lidarodom.models.checkpoint import load_checkpoint

    result, _ = adapted
    ckpt = load_checkpoint(result.checkpoint)
    record = ckpt.metrics["adaptation"]
    assert record["poses_read"] is False and record["pairs"]["train"] > 0
    assert 0 <= result.chosen_candidate <= len(TINY.anchors)
    run = predict_recording(recording, Predictor.load(result.checkpoint), any_sensor=True)
    speeds = np.array([row[3] for row in run.rows])
    assert len(speeds) >= 35 and np.all(np.isfinite(speeds))
    for name in ("adapt_report.md", "adapt_metrics.json"):
        assert (result.run_dir / name).stat().st_size > 0
    assert len(list((result.run_dir / "plots").glob("*.png"))) == 1
    from typer.testing import CliRunner

    from lidarodom.cli import app

    for args in (
        ["evaluate", str(result.checkpoint), str(recording), "--out", str(tmp_path / "report"), "--any-sensor"],
        ["export", str(result.checkpoint), "--onnx", str(tmp_path / "adapted.onnx")],
    ):
        ran = CliRunner().invoke(app, args)
        assert ran.exit_code == 0, ran.output
    assert (tmp_path / "report" / "metrics.json").is_file() and (tmp_path / "adapted.onnx").stat().st_size > 0
    # the student agrees with the teacher on the held-out tails about as well as before, or better
    for r in result.recordings:
        assert r.after["holdout"][0] <= 1.5 * r.before["holdout"][0] + 0.5


@pytest.mark.slow
def test_adapt_on_a_folder_of_scans_alone(recording, tmp_path):
    """velodyne, times and calib only: the poses and the IMU removed."""
    scans_only = tmp_path / "scans"
    shutil.copytree(recording, scans_only)
    for path in _truth_files(scans_only):
        path.unlink()
    config = TINY.model_copy(update={"anchors": [1.0]})
    result = adapt([scans_only], tmp_path / "run", config=config)
    assert result.checkpoint.is_file() and [r.label.rsplit(":", 1)[1] for r in result.recordings] == ["01"]


@pytest.mark.slow
def test_a_too_short_recording_is_refused_saying_how_many_pairs_are_needed(recording, tmp_path):
    short = tmp_path / "short"
    shutil.copytree(recording, short)
    for scan in sorted((short / "dataset" / "sequences" / "01" / "velodyne").glob("*.bin"))[6:]:
        scan.unlink()
    with pytest.raises(AdaptError, match=rf"short: \d usable pair.*at least {MIN_RECORDING_PAIRS} per recording"):
        adapt([short], tmp_path / "run", config=TINY)
    assert not (tmp_path / "run" / "best.pt").exists()
    from typer.testing import CliRunner

    from lidarodom.cli import app

    result = CliRunner().invoke(app, ["adapt", str(short), "--out", str(tmp_path / "run2")])
    assert result.exit_code == 1 and f"at least {MIN_RECORDING_PAIRS}" in " ".join(result.output.split())


@pytest.mark.slow
def test_a_killed_run_continues_from_its_cache_and_a_finished_one_is_kept(recording, adapted, monkeypatch):
    import lidarodom.adapt.teacher as teacher

    result, _ = adapted
    with pytest.raises(AdaptError, match="already holds a finished adaptation"):
        adapt([recording], result.run_dir, config=TINY)
    first = result.checkpoint.read_bytes()
    result.checkpoint.unlink()  # as if killed before its last step: the caches stay
    caches = sorted((result.run_dir / "cache").glob("*.npz"))
    caches[0].write_bytes(caches[0].read_bytes()[:1000])  # and one cache file cut by the kill
    calls = []
    real = teacher.teacher_poses
    monkeypatch.setattr(teacher, "teacher_poses", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = adapt([recording], result.run_dir, config=TINY)
    assert len(calls) == 1, "the intact cache is reused, the cut one read again"
    assert again.chosen_candidate == result.chosen_candidate
    assert len(again.checkpoint.read_bytes()) == len(first)
    with pytest.raises(AdaptError, match="other recordings or settings"):
        again.checkpoint.unlink()
        adapt([recording], result.run_dir, config=TINY.model_copy(update={"anchors": [3.0]}))


def test_the_sigma_factor_discounts_the_teachers_noise():
    rng = np.random.default_rng(0)
    n, true_scale = 20000, np.array([0.6, 1.5])
    sigma = rng.uniform(0.5, 2.0, size=(n, 2))
    noise = np.full((n, 2), 0.4)
    errors = rng.normal(size=(n, 2)) * sigma * true_scale + rng.normal(size=(n, 2)) * noise
    scale = fit_scale_with_noise(errors, sigma, noise)
    np.testing.assert_allclose(scale, true_scale, rtol=0.05)
    naive = fit_scale_with_noise(errors, sigma, np.zeros_like(noise))
    assert np.all(naive > scale), "without the teacher's noise the student is charged with it"
    within = within_sigma(errors, sigma * scale, noise, k=2.0)
    np.testing.assert_allclose(within, 0.9545, atol=0.01)


def test_the_sigma_factor_never_falls_below_a_quarter_of_the_plain_one():
    """Where the teacher's noise alone seems to explain the residuals, the student is not called perfect."""
    rng = np.random.default_rng(1)
    sigma, noise = np.ones((500, 2)), np.full((500, 2), 3.0)
    errors = rng.normal(size=(500, 2)) * 0.5
    plain = np.quantile(np.abs(errors), 0.9545, axis=0) / 2.0  # the two-sigma factor without the noise
    np.testing.assert_allclose(fit_scale_with_noise(errors, sigma, noise), 0.25 * plain)
    np.testing.assert_allclose(fit_scale_with_noise(errors, sigma, np.zeros_like(noise)), plain, rtol=0.01)


def test_sigma_calibration_checks_shapes():
    with pytest.raises(ValueError, match="must all be"):
        fit_scale_with_noise(np.zeros((3, 2)), np.ones((3, 2)), np.ones((2, 2)))


def test_a_teacher_locked_near_zero_is_dropped_but_a_faster_teacher_is_kept():
    """KISS-ICP's failure where nothing pins the forward motion is to read a standstill; a teacher
    faster than the model (the real drive it is meant to fix) is the case adaptation is for."""
    from collections import Counter

    from lidarodom.adapt.pairs import PairSet, drop_locked_teacher

    teacher = np.array([0.1, 12.0, 11.0, 0.05, 0.0])  # m/s
    student = np.array([11.0, 6.0, 11.0, 0.1, 11.0])  # locked, faster teacher, agree, standstill, locked (k=2)
    n = len(teacher)
    pairs = PairSet(
        x=np.zeros((n, 2, 8, 300), np.float32),
        y=np.stack([teacher, np.zeros(n)], axis=1),
        dt=np.full(n, 0.1),
        teacher_sigma=np.ones((n, 2)),
        recording=np.zeros(n, np.int64),
        step=np.array([1, 1, 1, 1, 2]),
        t=np.arange(n, dtype=float),
        holdout=np.zeros(n, bool),
        dropped=[Counter()],
        usable=[4],
    )
    kept = drop_locked_teacher(pairs, student)
    np.testing.assert_array_equal(kept.y[:, 0], [12.0, 11.0, 0.05])
    assert kept.dropped == [Counter({"teacher locked near zero": 1})] and kept.usable == [3]
    with pytest.raises(ValueError, match="student_speed"):
        drop_locked_teacher(pairs, student[:3])


def test_the_anchored_least_squares_goes_from_the_initial_weights_to_the_plain_fit():
    import torch

    from lidarodom.adapt.fit import _solve

    rng = np.random.default_rng(2)
    g = torch.as_tensor(rng.normal(size=(400, 5)))
    w_true, w0 = torch.arange(1.0, 6.0, dtype=torch.float64), torch.zeros(5, dtype=torch.float64)
    y = g @ w_true
    torch.testing.assert_close(_solve([(g, y, 1.0)], w0, 1e-9), w_true)
    torch.testing.assert_close(_solve([(g, y, 1.0)], w0, 1e9), w0, atol=1e-6, rtol=0)
    # a second set weighs in by its factor: two sets that disagree meet in between
    half = _solve([(g, y, 1.0), (g, torch.zeros_like(y), 1.0)], w0, 1e-9)
    torch.testing.assert_close(half, w_true / 2)
