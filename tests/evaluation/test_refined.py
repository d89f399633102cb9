"""``evaluate`` of a recording refines the pairs beyond the network's reach on the re-read scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _shared import street_of_posts as _posts
from _shared import street_seen_after as _seen_after
from lidarodom.evaluation.run import evaluate
from lidarodom.sources.kitti import write_kitti_bin

STEP_M, PERIOD_S = 2.5, 0.1  # 90 km/h at 10 Hz: beyond the plain network's reach


def _write_drive(root: Path, scans: list[np.ndarray], speed: float, yaw_rate: float) -> Path:
    """A KITTI-layout recording of ``scans`` (N, 3) at PERIOD_S, with an imu.csv of a constant motion."""
    seq = root / "dataset" / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for k, points in enumerate(scans):
        write_kitti_bin(seq / "velodyne" / f"{k:06d}.bin", np.c_[points, np.zeros(len(points))])
    (seq / "times.txt").write_text("".join(f"{k * PERIOD_S:.6e}\n" for k in range(len(scans))))
    t = np.arange(0.0, (len(scans) - 1) * PERIOD_S + 0.011, 0.01)
    (seq / "imu.csv").write_text("t,speed,yaw_rate\n" + "".join(f"{x:.2f},{speed:.6f},{yaw_rate}\n" for x in t))
    return root


def _evaluate(data: Path, out: Path, refine: bool):
    return evaluate("default", data, out, baselines=[], any_sensor=True, row_check=False, filtered=False, refine=refine)


@pytest.fixture(scope="module")
def fast_street(tmp_path_factory) -> Path:
    """5 scans along the street of posts, 2.5 m apart."""
    world = _posts(0)
    scans = [_seen_after(world, k * STEP_M, 0.0) for k in range(5)]
    return _write_drive(tmp_path_factory.mktemp("fast_street"), scans, STEP_M / PERIOD_S, 0.0)


@pytest.mark.parametrize("refine", [True, False])
def test_evaluate_refines_the_fast_pairs_and_says_so(fast_street, tmp_path, refine):
    result = _evaluate(fast_street, tmp_path / "report", refine)
    summary, speed = result.metrics["refinement"], result.predictions["network"][:, 0]
    assert len(speed) == 4
    if refine:
        assert summary["enabled"] and summary["refined"] == summary["accepted"] == 4 and summary["refused"] == 0
        np.testing.assert_allclose(speed * PERIOD_S, STEP_M, atol=0.15)
    else:
        assert not summary["enabled"] and summary["refined"] == 0
        assert np.all(speed * PERIOD_S < STEP_M - 0.4)  # the plain network reads low


def test_predict_refines_the_same_pairs_streaming_and_counts_them(fast_street):
    from lidarodom.inference.prediction_outputs import load_predictor, summary_lines
    from lidarodom.inference.recording import predict_recording

    run = predict_recording(fast_street, load_predictor("default"), any_sensor=True, check_rows=False)
    assert run.refined == (4, 0)
    np.testing.assert_allclose([e.speed * PERIOD_S for e in run.estimates], STEP_M, atol=0.15)
    assert any("4 estimate(s) refined" in line for line in summary_lines(run, "stdout"))
    plain = predict_recording(fast_street, load_predictor("default", refine=False), any_sensor=True, check_rows=False)
    assert plain.refined == (0, 0) and not any("refined" in line for line in summary_lines(plain, "stdout"))


def test_a_mirrored_dataset_is_refused_not_refined_against_unmirrored_scans(fast_street, tmp_path):
    from lidarodom.data.dataset import PairDataset
    from lidarodom.data.store import open_store
    from lidarodom.evaluation.refined import refine_dataset
    from lidarodom.inference.prediction_outputs import load_predictor

    evaluate("default", fast_street, tmp_path / "r", baselines=[], any_sensor=True, row_check=False, filtered=False)
    store = open_store(tmp_path / "r" / "store")
    dataset = PairDataset(store, mirror=True)
    predictor = load_predictor("default")
    plain = predictor.predict_dataset(dataset, return_sigma=True, return_quality=True)
    with pytest.raises(ValueError, match="mirrored dataset cannot be refined"):
        refine_dataset(predictor, store, dataset, plain)


@pytest.fixture(scope="module")
def planar_street_drive(tmp_path_factory) -> Path:
    """4 scans of the street of planes at 12 m/s, turning at 0.1 rad/s."""
    from _shared import planar_street
    from lidarodom.inference.registration import warp_points

    rng = np.random.default_rng(0)
    scans = [warp_points(planar_street(rng, 30_000), speed=12.0, yaw_rate=0.1, dt=k * PERIOD_S) for k in range(4)]
    return _write_drive(tmp_path_factory.mktemp("planar_street"), scans, 12.0, 0.1)


@pytest.mark.parametrize("refine", [True, False])
def test_evaluate_registers_every_pair_on_its_scans(planar_street_drive, tmp_path, refine):
    result = _evaluate(planar_street_drive, tmp_path / "r", refine)
    summary, estimate = result.metrics["registration"], result.predictions["network"]
    if refine:
        assert summary["enabled"] and summary["registered"] == summary["accepted"] == 3
        assert np.all(np.abs(estimate - [12.0, 0.1]) < [0.05, 0.003]), estimate
    else:
        assert not summary["enabled"] and summary["registered"] == 0
        assert np.abs(estimate[:, 0] - 12.0).max() > 0.05


def test_a_store_simulated_without_scans_is_not_recast_to_be_registered(tmp_path):
    pytest.importorskip("embreex", reason="needs the simulator's ray casting (extra 'sim')")
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    preset = make_preset("tiny", seed=1)
    drive = preset.drives[0].model_copy(update={"n_frames": 6})
    stream_to_store(Simulation(preset.model_copy(update={"drives": [drive]})), tmp_path / "s.store")
    result = evaluate("default", tmp_path / "s.store", tmp_path / "r", baselines=[], row_check=False, filtered=False)
    summary = result.metrics["registration"]
    assert summary["enabled"] and summary["registered"] == 0 and summary["simulated"] == ["00"]
    assert summary["without_scans"] == []
    assert not any("refined" in w for w in result.metrics["warnings"])  # said in metrics.json, not warned


def test_a_sequence_whose_scans_fail_midway_keeps_every_estimate_and_is_warned(
    planar_street_drive, tmp_path, monkeypatch
):
    import lidarodom.evaluation.refined as refined

    plain = _evaluate(planar_street_drive, tmp_path / "plain", False).predictions["network"]
    real_scans_of = refined.scans_of

    def failing_scans_of(store, name):
        scans, times, frames = real_scans_of(store, name)

        def scans_then_failure():
            for k, points in enumerate(scans):
                if k == 3:
                    raise OSError(f"{name}: frame 3 unreadable")
                yield points

        return scans_then_failure(), times, frames

    monkeypatch.setattr(refined, "scans_of", failing_scans_of)
    result = _evaluate(planar_street_drive, tmp_path / "failed", True)
    summary = result.metrics["registration"]
    assert summary["without_scans"] == ["00"] and summary["registered"] == summary["accepted"] == 0
    np.testing.assert_array_equal(result.predictions["network"], plain)  # the first pairs were not kept either
    assert any("not refined" in w and "00" in w for w in result.metrics["warnings"])
