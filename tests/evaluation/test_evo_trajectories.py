"""`evaluate` writes TUM and KITTI trajectories; evo (its Python API) reads them and agrees with our figures.

Our drift (:func:`segment_drift`) is the KITTI devkit's: segments of 100 ... 800 m from every
``step``-th frame (10 in the report), ending at the first frame at least that far along the
true path.  evo's RPE (delta in metres, all pairs, pairs from the reference) starts at every
frame and ends at the frame nearest the distance.  With the same start frames (``step=1``)
the overall figures (translation %, deg/100 m) agree within 1 %; the report's every-10th-frame
figure averages over a tenth of the starts, which on a short drive moves it by up to ~3 %
(measured: 2.7 % on the 0.8 km drive below), so it is checked against our own computation on
the files instead.  The end-point error is evo's APE (translation, no alignment) at the last
pose: the same number.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.evaluation import evaluate
from lidarodom.evaluation.trajectory import dead_reckon, endpoint_error, kitti_text, segment_drift, tum_text
from lidarodom.image import PAPER_SPEC
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

pytest.importorskip("evo", reason="needs the 'evo' extra")
from evo.core import metrics as evo_metrics
from evo.tools import file_interface

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::PendingDeprecationWarning")


def evo_figures(ref_path, est_path, lengths) -> dict:
    """evo's APE and RPE on two TUM files: end-point error, mean drift per length and overall."""
    ref, est = (
        file_interface.read_tum_trajectory_file(str(ref_path)),
        file_interface.read_tum_trajectory_file(str(est_path)),
    )
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    out = {"endpoint_error_m": float(ape.error[-1]), "segments": {}}
    trans, rot = [], []
    for length in lengths:
        per = {}
        for relation, key in (
            (evo_metrics.PoseRelation.translation_part, "translation_pct"),
            (evo_metrics.PoseRelation.rotation_angle_deg, "rotation_deg_per_100m"),
        ):
            rpe = evo_metrics.RPE(
                relation,
                delta=length,
                delta_unit=evo_metrics.Unit.meters,
                rel_delta_tol=0.01,
                all_pairs=True,
                pairs_from_reference=True,
            )
            rpe.process_data((ref, est))
            per[key] = 100 * rpe.error / length
        out["segments"][length] = {k: float(v.mean()) for k, v in per.items()}
        trans.append(per["translation_pct"])
        rot.append(per["rotation_deg_per_100m"])
    if trans:
        out["translation_pct"] = float(np.concatenate(trans).mean())
        out["rotation_deg_per_100m"] = float(np.concatenate(rot).mean())
    return out


def _agree(ours: float, theirs: float, rel: float) -> bool:
    return abs(ours - theirs) <= rel * abs(ours)


@pytest.mark.slow
def test_evo_agrees_with_our_drift_and_endpoint_error_on_a_long_drive(tmp_path):
    """3 km, a 1 % speed bias, a yaw-rate bias and noise: the error pattern of a real model."""
    rng = np.random.default_rng(0)
    n, dt = 3000, 0.1
    t = np.arange(n) * dt
    v = 10 + 3 * np.sin(t / 20)
    w = 0.15 * np.sin(t / 7) + 0.05 * np.sin(t / 31)
    truth = dead_reckon(v, w, np.full(n, dt))
    est = dead_reckon(1.01 * v + rng.normal(0, 0.5, n), w + 0.002 + rng.normal(0, 0.02, n), np.full(n, dt))
    times = np.concatenate([[0.0], t + dt])
    (tmp_path / "truth.tum").write_text(tum_text(times, truth))
    (tmp_path / "est.tum").write_text(tum_text(times, est))
    ours = {**endpoint_error(truth, est), "drift": segment_drift(truth, est, step=1)}
    lengths = [s["length_m"] for s in ours["drift"]["segments"]]
    assert len(lengths) == 8
    theirs = evo_figures(tmp_path / "truth.tum", tmp_path / "est.tum", lengths)
    assert theirs["endpoint_error_m"] == pytest.approx(ours["endpoint_error_m"], rel=1e-6)
    for key in ("translation_pct", "rotation_deg_per_100m"):
        assert _agree(ours["drift"][key], theirs[key], 0.01), (key, ours["drift"][key], theirs[key])
        for seg in ours["drift"]["segments"]:
            assert _agree(seg[key], theirs["segments"][seg["length_m"]][key], 0.02), (key, seg)
    # the KITTI file holds the same poses
    (tmp_path / "est.kitti").write_text(kitti_text(est))
    kitti = file_interface.read_kitti_poses_file(str(tmp_path / "est.kitti"))
    np.testing.assert_allclose(kitti.positions_xyz[:, :2], est[:, :2], atol=1e-5)
    tum = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    np.testing.assert_allclose(tum.positions_xyz, kitti.positions_xyz, atol=1e-5)
    np.testing.assert_allclose(tum.timestamps, times, atol=1e-9)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """evaluate over a synthetic 1000-frame test drive (~0.8 km), a random network and two baselines."""
    root = tmp_path_factory.mktemp("evo")
    store = make_synthetic_store(root / "store", n_train=20, n_test=1000, seed=4)
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16}
    model = create_model("odonet", **kwargs)
    ckpt = save_checkpoint(
        Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [7.0, 0.0], [3.0, 0.2], model.state_dict()),
        root / "model.pt",
    )
    return evaluate(ckpt, store, root / "report", baselines=["constant", "zero"])


@pytest.mark.slow
def test_evaluate_writes_tum_and_kitti_for_every_model_and_the_truth(report):
    folder = report.out_dir / "trajectories" / "test"
    names = {p.name for p in folder.iterdir()}
    assert names == {f"{m}.{ext}" for m in ("truth", "network", "constant", "zero") for ext in ("tum", "kitti")}
    n = report.metrics["n_transitions"] + 1
    for model in ("truth", "network"):
        tum = file_interface.read_tum_trajectory_file(str(folder / f"{model}.tum"))
        kitti = file_interface.read_kitti_poses_file(str(folder / f"{model}.kitti"))
        assert tum.num_poses == kitti.num_poses == n
        np.testing.assert_allclose(tum.positions_xyz, kitti.positions_xyz, atol=1e-5)


def _planar(path) -> np.ndarray:
    """(x, y, yaw) of a TUM file, read by evo."""
    traj = file_interface.read_tum_trajectory_file(str(path))
    q = traj.orientations_quat_wxyz
    return np.column_stack([traj.positions_xyz[:, :2], 2 * np.arctan2(q[:, 3], q[:, 0])])


def test_evo_on_the_reports_files_agrees_with_its_metrics(report):
    folder = report.out_dir / "trajectories" / "test"
    written = json.loads((report.out_dir / "metrics.json").read_text())["trajectory"]["test"]
    truth = _planar(folder / "truth.tum")
    checked = 0
    for model in ("network", "constant"):
        reported = written[model]
        est = _planar(folder / f"{model}.tum")
        # the files reproduce the report's figures ...
        again = segment_drift(truth, est)
        for key in ("translation_pct", "rotation_deg_per_100m"):
            assert again[key] == pytest.approx(reported["drift"][key], rel=1e-6)
        # ... and evo agrees with our drift over the same start frames, and with the end-point error
        ours = segment_drift(truth, est, step=1)
        lengths = [s["length_m"] for s in ours["segments"]]
        assert lengths, "the drive is long enough for 100 m segments"
        theirs = evo_figures(folder / "truth.tum", folder / f"{model}.tum", lengths)
        assert theirs["endpoint_error_m"] == pytest.approx(reported["endpoint_error_m"], rel=1e-6, abs=1e-6)
        for key in ("translation_pct", "rotation_deg_per_100m"):
            assert _agree(ours[key], theirs[key], 0.01), (model, key, ours[key], theirs[key])
            checked += 1
    assert checked == 4


# -- .kitti files in the recording's own pose frame ------------------------------------------------
KITTI_MINI = Path("/work/shared/data/real/kitti_odom_mini/dataset")


def _random_checkpoint(path) -> Path:
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16}
    model = create_model("odonet", **kwargs)
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [7.0, 0.0], [3.0, 0.2], model.state_dict())
    return save_checkpoint(ckpt, path)


def _kitti_poses(path) -> np.ndarray:
    """(N, 4, 4) of a KITTI pose file, read by evo."""
    return np.array(file_interface.read_kitti_poses_file(str(path)).poses_se3)


def _ape(reference: np.ndarray, estimate: np.ndarray) -> float:
    """evo's APE (translation, no alignment) RMSE between two lists of poses."""
    from evo.core.trajectory import PosePath3D

    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((PosePath3D(poses_se3=list(reference)), PosePath3D(poses_se3=list(estimate))))
    return float(ape.get_statistic(evo_metrics.StatisticsType.rmse))


def _check_pose_frame(report_dir: Path, seq: str, pose_file: Path, frames: np.ndarray, tr: np.ndarray) -> float:
    """truth.kitti is the recording's poses at ``frames``; every model starts at the first one. Returns evo's
    APE, in the recording's frame, of the dead-reckoned true motion (what a perfect network gives)."""
    from lidarodom.evaluation.trajectory import in_pose_frame

    recorded = _kitti_poses(pose_file)[frames]
    folder = report_dir / "trajectories" / seq
    truth = _kitti_poses(folder / "truth.kitti")
    np.testing.assert_allclose(truth, recorded, rtol=1e-8, atol=1e-9)  # %.9e: float precision
    assert _ape(recorded, truth) < 1e-6  # evo_ape kitti poses/NN.txt truth.kitti, no --align: ~0
    for model in ("network", "constant"):
        np.testing.assert_allclose(_kitti_poses(folder / f"{model}.kitti")[0], recorded[0], rtol=1e-8, atol=1e-9)
    perfect = in_pose_frame(_planar(folder / "truth.tum"), start_pose=recorded[0], T_pose_sensor=tr)
    return _ape(recorded, perfect)


def test_kitti_trajectories_are_in_the_recordings_pose_frame(tmp_path):
    """A KITTI-layout recording: its poses (cam0) and Tr, the truth written as the poses themselves."""
    from _synthetic import KITTI_TR, write_kitti_sequence

    root = tmp_path / "rec"
    write_kitti_sequence(root, "00", n=12, speed=8.0, yaw_rate=0.3)
    report = evaluate(
        _random_checkpoint(tmp_path / "m.pt"), root, tmp_path / "report", baselines=["constant"], row_check=False
    )
    tr = np.eye(4)
    tr[:3, :4] = KITTI_TR.reshape(3, 4)
    frames = np.arange(12)  # frame 0 (the first transition's start), then 1..11
    assert report.metrics["n_transitions"] == 11
    ape = _check_pose_frame(report.out_dir, "00", root / "dataset" / "poses" / "00.txt", frames, tr)
    assert ape < 1e-3  # the labels' chords integrated as arcs, back in cam0: within a millimetre


@pytest.mark.skipif(not KITTI_MINI.is_dir(), reason="needs /work/shared/data/real/kitti_odom_mini")
def test_real_kitti_trajectories_start_at_the_recordings_pose_and_truth_is_its_poses(tmp_path):
    """Real KITTI (sequences 07 and 09, 10 scans each): truth.kitti equals poses/NN.txt for the evaluated
    frames, evo's APE of it against the poses is ~0 without alignment, and every model starts at the
    recording's first pose; the perfect network's track stays within centimetres in cam0's frame."""
    from lidarodom.sources.kitti import read_kitti_calib

    root = tmp_path / "kitti"
    (root / "sequences").mkdir(parents=True)
    (root / "poses").mkdir()
    for seq in ("07", "09"):
        (root / "sequences" / seq).symlink_to(KITTI_MINI / "sequences" / seq)
        (root / "poses" / f"{seq}.txt").symlink_to(KITTI_MINI / "poses" / f"{seq}.txt")
    report = evaluate(
        _random_checkpoint(tmp_path / "m.pt"),
        root,
        tmp_path / "report",
        baselines=["constant"],
        any_sensor=True,
        row_check=False,
    )
    for seq in ("07", "09"):
        tr = np.eye(4)
        tr[:3, :4] = read_kitti_calib(root / "sequences" / seq / "calib.txt")["Tr"].reshape(3, 4)
        frames = np.arange(10)
        ape = _check_pose_frame(report.out_dir, seq, root / "poses" / f"{seq}.txt", frames, tr)
        assert ape < 0.05, (seq, ape)  # the vehicle frame gave metres (6.5 m on a 10 m drive)
