"""KITTI odometry source: real mini data set, synthetic layouts and every kind of bad input."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from _synthetic import expected_pose_labels, write_kitti_sequence, write_manifest
from lidarodom.data.build import build_store
from lidarodom.data.store import open_store, valid_pairs
from lidarodom.sources import SourceError, open_source
from lidarodom.sources.kitti import open_kitti, read_kitti_bin, write_kitti_bin


def test_kitti_mini_gives_63_pairs_matching_derived_gt(kitti_mini, tmp_path):
    reports = build_store(open_source(kitti_mini), tmp_path / "s", workers=1)
    assert sum(r.pairs for r in reports) == 63
    with open(kitti_mini / "derived_motion_gt.csv", newline="") as fh:
        expected = {(r["sequence"], int(r["frame_to"])): r for r in csv.DictReader(fh)}
    store = open_store(tmp_path / "s")
    seen = 0
    for s in store.sequences:
        for i in valid_pairs(s.times, s.labels):
            row = expected[(s.name, int(s.frames[i]))]
            assert abs(s.labels[i, 0] * 3.6 - float(row["speed_kmh_kittigt"])) < 0.01
            assert abs(np.degrees(s.labels[i, 1]) - float(row["yawrate_degs_kittigt"])) < 0.01
            seen += 1
    assert seen == 63 == len(expected)
    assert {s.entry["label_source"] for s in store.sequences} == {"poses"}


def test_pose_labels_of_a_synthetic_arc(tmp_path):
    write_kitti_sequence(tmp_path, "03", n=6, speed=12.0, yaw_rate=0.3)
    (seq,) = open_kitti(tmp_path)
    lab = seq.labels(np.arange(len(seq)))
    v, w = expected_pose_labels(0.1, 12.0, 0.3)
    # KITTI's Tr is orthonormal to about 1e-7 only, hence the tolerance
    np.testing.assert_allclose(lab.speed, v, rtol=1e-6)
    np.testing.assert_allclose(lab.yaw_rate, w, rtol=1e-6)


def test_imu_csv_is_the_default_and_poses_an_option(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=5, speed=8.0, yaw_rate=0.5, imu=True)
    (auto,) = open_kitti(tmp_path)
    lab = auto.labels(np.arange(5))
    assert lab.source == "imu"
    np.testing.assert_allclose(lab.speed, 8.0)
    np.testing.assert_allclose(lab.yaw_rate, 0.5)
    (poses,) = open_kitti(tmp_path, labels="poses")
    assert poses.labels(np.arange(5)).source == "poses"
    (true,) = open_kitti(tmp_path, labels="imu-true")
    np.testing.assert_allclose(true.labels(np.arange(5)).speed, 8.5)


def test_manifest_roles_and_areas_reach_the_store(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=4)
    write_kitti_sequence(tmp_path, "01", n=4)
    write_manifest(
        tmp_path, {"00": {"role": "train", "areas": ["A"] * 4}, "01": {"role": "test", "areas": ["A", "A", "B", "B"]}}
    )
    build_store(open_source(tmp_path), tmp_path / "s", workers=1)
    store = open_store(tmp_path / "s")
    assert [s.role for s in store.sequences] == ["train", "test"]
    assert list(store.sequences[1].areas) == ["A", "A", "B", "B"]


def test_a_mixed_simulation_names_each_drives_sensor(tmp_path):
    """The wide preset's manifest says "mixed" and gives every drive its own sensor."""
    import json

    write_kitti_sequence(tmp_path, "00", n=4)
    write_kitti_sequence(tmp_path, "01", n=4)
    write_manifest(tmp_path, {"00": {"role": "train", "areas": ["A"] * 4}, "01": {"role": "test", "areas": ["B"] * 4}})
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["sensor"] = "mixed"
    manifest["sequences"][0]["sensor"], manifest["sequences"][1]["sensor"] = "vlp16", "os1-128"
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert [s.sensor for s in open_kitti(tmp_path)] == ["vlp16", "os1-128"]
    del manifest["sequences"][1]["sensor"]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SourceError, match="unknown sensor 'mixed'"):
        open_kitti(tmp_path)


def test_partial_download_matches_scans_and_poses_by_frame_number(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=10, missing=(4,))
    (seq,) = open_kitti(tmp_path)
    assert list(seq.frame_numbers) == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    reports = build_store([seq], tmp_path / "s", workers=1)
    assert reports[0].pairs == 7  # 3->5 spans 0.2 s, over 1.5x the nominal 0.1 s: a gap, not a pair


def test_truncated_bin_is_skipped_and_counted_or_an_error_when_strict(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=6)
    path = seq_dir / "velodyne" / "000002.bin"
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(ValueError, match="000002.bin.*multiple of 16"):
        read_kitti_bin(path)
    reports = build_store(open_kitti(tmp_path), tmp_path / "s", workers=1)
    assert reports[0].skipped == {"unreadable scan": 1}
    assert reports[0].stored == 5 and any("000002.bin" in w for w in reports[0].warnings)
    with pytest.raises(SourceError, match="000002.bin, frame 2"):
        build_store(open_kitti(tmp_path), tmp_path / "strict", workers=1, strict=True)


def test_nonfinite_points_are_dropped_and_counted_empty_scans_skipped(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=6)
    pts = read_kitti_bin(seq_dir / "velodyne" / "000001.bin").copy()
    pts[:7, 0] = np.nan
    pts[7:10, 2] = np.inf
    write_kitti_bin(seq_dir / "velodyne" / "000001.bin", pts)
    write_kitti_bin(seq_dir / "velodyne" / "000003.bin", np.zeros((0, 4), np.float32))
    nan_only = np.full((5, 4), np.nan, np.float32)
    write_kitti_bin(seq_dir / "velodyne" / "000004.bin", nan_only)
    (rep,) = build_store(open_kitti(tmp_path), tmp_path / "s", workers=1)
    assert rep.nonfinite_points == 10 + 5
    assert rep.skipped == {"empty scan": 2}
    assert rep.stored == 4


@pytest.mark.parametrize("kind", ["non-monotonic", "duplicate"])
def test_bad_timestamps_are_errors_naming_file_and_frame(tmp_path, kind):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=6)
    t = np.loadtxt(seq_dir / "times.txt")
    t[3] = t[2] if kind == "duplicate" else t[2] - 0.05
    np.savetxt(seq_dir / "times.txt", t)
    with pytest.raises(SourceError, match=rf"times.txt: frame 3: {kind} timestamp"):
        open_kitti(tmp_path)


def test_missing_tr_is_a_clear_error(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=4, with_tr=False)
    with pytest.raises(SourceError, match=r"calib.txt: no 'Tr:' line"):
        open_kitti(tmp_path)


def test_poses_missing_for_some_frames_give_no_label_not_a_guess(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=8, n_poses=5)
    (rep,) = build_store(open_kitti(tmp_path), tmp_path / "s", workers=1)
    assert rep.no_label == 3 and rep.pairs == 4
    labels = open_store(tmp_path / "s").sequences[0].labels
    assert np.isnan(labels[5:]).all() and np.isfinite(labels[1:5]).all()


def test_imu_in_wrong_units_is_an_error(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=5, imu=True)
    text = (seq_dir / "imu.csv").read_text().replace("10.000000", "200.000000")
    (seq_dir / "imu.csv").write_text(text)
    with pytest.raises(SourceError, match=r"speed 200 m/s.*Wrong units"):
        build_store(open_kitti(tmp_path), tmp_path / "s", workers=1)
    assert not (tmp_path / "s" / "store.json").exists()


def test_imu_csv_units_from_the_header(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=5, imu=True, speed=10.0, yaw_rate=0.5)
    ti = np.arange(0, 0.5, 0.01)
    rows = np.stack([ti, np.full_like(ti, 36.0), np.full_like(ti, np.degrees(0.5))], axis=1)
    np.savetxt(seq_dir / "imu.csv", rows, delimiter=",", header="time,speed[km/h],yaw_rate_degs", comments="")
    lab = open_kitti(tmp_path)[0].labels(np.arange(5))
    np.testing.assert_allclose(lab.speed, 10.0)
    np.testing.assert_allclose(lab.yaw_rate, 0.5)


def test_imu_not_covering_a_transition_gives_nan(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=6, imu=True)
    lines = (seq_dir / "imu.csv").read_text().splitlines()
    (seq_dir / "imu.csv").write_text("\n".join(lines[:36]) + "\n")  # samples up to 0.34 s
    lab = open_kitti(tmp_path)[0].labels(np.arange(6))
    assert np.isfinite(lab.speed[:3]).all() and np.isnan(lab.speed[3:]).all()


def test_no_scans_is_an_error(tmp_path):
    (tmp_path / "dataset" / "sequences" / "00").mkdir(parents=True)
    with pytest.raises(SourceError, match="no KITTI odometry sequences"):
        open_kitti(tmp_path)
