"""PCD folder and KITTI raw drive round trips, and the format registry."""

from __future__ import annotations

import numpy as np
import pytest

from _synthetic import synthetic_scan, write_kitti_sequence
from lidarodom.data.build import build_store
from lidarodom.data.store import open_store
from lidarodom.sources import SourceError, guess_format, open_source
from lidarodom.sources.kitti import write_kitti_bin


def _write_gt(path, t_end, speed=5.0, yaw_rate=-0.2, header="t,speed_kmh,yaw_rate[deg/s]"):
    t = np.arange(0.0, t_end, 0.02)
    rows = np.stack([t, np.full_like(t, speed * 3.6), np.full_like(t, np.degrees(yaw_rate))], axis=1)
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.6f")


def test_pcd_folder_round_trip(tmp_path):
    pytest.importorskip("pypcd4")
    from lidarodom.sources.pcd import read_pcd, write_pcd

    folder = tmp_path / "drive"
    folder.mkdir()
    scans = [synthetic_scan(k) for k in range(4)]
    for k, pts in enumerate(scans):
        write_pcd(folder / f"{k:04d}.pcd", pts)
    (folder / "times.csv").write_text("file,t\n" + "".join(f"{k:04d}.pcd,{0.1 * k:.3f}\n" for k in range(4)))
    _write_gt(folder / "gt.csv", 0.5)
    np.testing.assert_array_equal(read_pcd(folder / "0002.pcd"), scans[2])
    assert guess_format(folder) == "pcd"
    (seq,) = open_source(folder)
    np.testing.assert_array_equal(seq[1].points, scans[1])
    lab = seq.labels(np.arange(4))
    np.testing.assert_allclose(lab.speed, 5.0)
    np.testing.assert_allclose(lab.yaw_rate, -0.2)
    (rep,) = build_store([seq], tmp_path / "s", workers=1)
    assert rep.pairs == 3 and open_store(tmp_path / "s").sequences[0].meta["format"] == "pcd"


def test_pcd_folder_errors(tmp_path):
    pytest.importorskip("pypcd4")
    from lidarodom.sources.pcd import write_pcd

    folder = tmp_path / "d"
    folder.mkdir()
    write_pcd(folder / "0.pcd", synthetic_scan(0))
    with pytest.raises(SourceError, match="no times.csv"):
        open_source(folder)
    (folder / "times.txt").write_text("0.0\n")
    with pytest.raises(SourceError, match="no ground truth"):
        open_source(folder)
    (folder / "gt.csv").write_text("t,speed[mph],yaw_rate\n0,1,0\n")
    with pytest.raises(SourceError, match="unknown unit 'mph'"):
        open_source(folder)
    (folder / "bad.pcd").write_bytes(b"# .PCD v0.7\nFIELDS x y\ngarbage")
    (folder / "times.txt").write_text("0.0\n0.1\n")
    _write_gt(folder / "gt.csv", 0.5)
    (seq,) = open_source(folder)
    with pytest.raises(SourceError, match="bad.pcd: unreadable PCD"):
        seq.read_points(1)


def _write_raw_drive(root, n=6, missing_oxts=()):
    drive = root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (drive / "oxts" / "data").mkdir(parents=True)
    stamps = [f"2011-09-26 13:02:{25 + 0.1 * k:012.9f}" for k in range(n)]
    for k in range(n):
        write_kitti_bin(drive / "velodyne_points" / "data" / f"{k:010d}.bin", synthetic_scan(k))
        if k not in missing_oxts:
            oxts = np.zeros(30)
            oxts[8], oxts[9], oxts[22] = 6.0, 0.0, 0.25  # vf, vl, wu
            (drive / "oxts" / "data" / f"{k:010d}.txt").write_text(" ".join(map(str, oxts)))
    for name in ("velodyne_points/timestamps.txt", "oxts/timestamps.txt"):
        (drive / name).write_text("\n".join(stamps) + "\n")
    return drive


def test_kitti_raw_with_oxts(tmp_path):
    drive = _write_raw_drive(tmp_path, missing_oxts=(3,))
    assert guess_format(drive) == "kitti-raw" == guess_format(drive.parent)
    (seq,) = open_source(drive.parent)
    assert np.diff(seq.times) == pytest.approx([0.1] * 5, abs=1e-6)
    lab = seq.labels(np.arange(6))
    np.testing.assert_allclose(lab.speed, 6.0)
    np.testing.assert_allclose(lab.yaw_rate, 0.25)
    (rep,) = build_store([seq], tmp_path / "s", workers=1)
    assert rep.pairs == 5 and rep.label_source == "oxts"


def test_registry_guesses_and_rejects(tmp_path):
    write_kitti_sequence(tmp_path / "k", "00", n=2)
    assert guess_format(tmp_path / "k") == "kitti"
    assert guess_format(tmp_path / "k" / "dataset" / "sequences" / "00") == "kitti"
    for name, fmt in (("a.pcap", "pcap"), ("a.bag", "rosbag"), ("a.mcap", "rosbag"), ("a.db3", "rosbag")):
        (tmp_path / name).write_bytes(b"")
        assert guess_format(tmp_path / name) == fmt
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(SourceError, match="unknown recording type"):
        guess_format(tmp_path / "x.txt")
    with pytest.raises(SourceError, match="unknown format"):
        open_source(tmp_path / "k", "zarr")
    with pytest.raises(SourceError, match="do not apply"):
        open_source(tmp_path / "k", "kitti", scan_topic="/x")


def test_holes_in_a_ground_truth_stream_spoil_only_the_transitions_they_overlap():
    from lidarodom.sources.streams import GroundTruthStream

    t = np.r_[np.arange(0.0, 1.0, 0.01), np.arange(1.5, 2.0, 0.01), np.arange(2.6, 3.0, 0.01)]
    gt = GroundTruthStream(t, np.full_like(t, 3.0), np.zeros_like(t), "test", max_gap_s=0.25)
    edges = np.arange(0.05, 2.95, 0.1)
    lab = gt.labels_for(edges)
    lo, hi = edges[:-1], edges[1:]
    holes = ((lo < 1.5) & (hi > t[99])) | ((lo < 2.6) & (hi > t[149]))
    assert np.isnan(lab.speed[holes]).all() and np.allclose(lab.speed[~holes], 3.0)
