"""The written dataset: KITTI layout, determinism, poses vs. instruments, bounds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lidarodom.geometry import kitti_line_to_transform, yaw_of
from lidarodom.labels import mean_over_intervals, motion_from_poses
from lidarodom.sim import Simulation, make_preset, write_kitti_dataset
from lidarodom.sources.kitti import read_kitti_bin


def _read_imu(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, i] for i, name in enumerate(header)}


def _lidar_poses(seq_dir: Path, pose_file: Path) -> np.ndarray:
    calib = dict(line.split(":", 1) for line in seq_dir.joinpath("calib.txt").read_text().splitlines())
    tr = kitti_line_to_transform(np.array(calib["Tr"].split(), float))
    P = kitti_line_to_transform(np.loadtxt(pose_file))
    return np.linalg.inv(tr) @ P @ tr


@pytest.mark.slow
def test_kitti_layout_and_manifest(tiny_out):
    out, manifest = tiny_out
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert manifest["seed"] == 3 and manifest["preset"] == "tiny" and manifest["sensor"] == "vlp16"
    roles = {s["sequence"]: s["role"] for s in manifest["sequences"]}
    assert roles == {"00": "train", "01": "test"}
    for seq in manifest["sequences"]:
        d = out / "dataset" / "sequences" / seq["sequence"]
        n = seq["n_frames"]
        assert sorted(p.name for p in (d / "velodyne").iterdir()) == [f"{i:06d}.bin" for i in range(n)]
        assert len(np.loadtxt(d / "times.txt")) == n
        assert len(np.loadtxt(out / "dataset" / "poses" / f"{seq['sequence']}.txt")) == n
        calib = (d / "calib.txt").read_text().splitlines()
        assert [line.split(":")[0] for line in calib] == ["P0", "P1", "P2", "P3", "Tr"]
        assert len(seq["frame_areas"]) == n and set(seq["frame_areas"]) <= {"A", "B"}
        assert (d / "imu.csv").read_text().startswith("t,speed,yaw_rate,")
        assert (d / "velodyne.pcap").stat().st_size > 0
    assert not list(out.rglob("*.tmp"))


def test_scans_are_float32_points_in_range(tiny_out):
    out, _ = tiny_out
    pts = read_kitti_bin(out / "dataset" / "sequences" / "00" / "velodyne" / "000010.bin")
    r = np.linalg.norm(pts[:, :3], axis=1)
    assert 15_000 < len(pts) < 28_800  # some rays go into the sky or are lost
    assert r.min() >= 0.5 and r.max() <= 100.0
    assert pts[:, 3].min() >= 0.0 and pts[:, 3].max() <= 1.0
    assert np.percentile(pts[:, 2], 5) == pytest.approx(-1.8, abs=0.1)  # the road under a 1.8 m roof sensor


@pytest.mark.slow
def test_same_seed_same_files_other_seed_other_files(tiny_out, tmp_path):
    out, _ = tiny_out
    again = tmp_path / "again"
    write_kitti_dataset(Simulation(make_preset("tiny", seed=3)), again, pcap=True)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (again / rel).read_bytes(), rel
    other = Simulation(make_preset("tiny", seed=4))
    assert not np.array_equal(
        next(other.iter_frames()).points,
        read_kitti_bin(out / "dataset" / "sequences" / "00" / "velodyne" / "000000.bin"),
    )


@pytest.mark.parametrize("seq", ["00", "01"])
def test_poses_agree_with_the_100hz_streams(tiny_out, seq):
    out, _ = tiny_out
    d = out / "dataset" / "sequences" / seq
    T = _lidar_poses(d, out / "dataset" / "poses" / f"{seq}.txt")
    times = np.loadtxt(d / "times.txt")
    imu = _read_imu(d / "imu.csv")
    # Labels from poses (SPEC: Tr^-1 P Tr) match the means of the true streams over each transition.
    speed, yaw_rate = motion_from_poses(T, times)
    mean_v = mean_over_intervals(imu["t"], imu["speed_true"], times)
    mean_w = mean_over_intervals(imu["t"], imu["yaw_rate_true"], times)
    assert np.max(np.abs(speed - mean_v)) < 0.02  # m/s
    assert np.max(np.abs(yaw_rate - mean_w)) < np.radians(0.2)
    assert np.max(np.abs(imu["speed"] - imu["speed_true"])) < 0.15  # the noisy speedometer
    # Dead reckoning with the 100 Hz streams reproduces the trajectory.
    t = imu["t"]
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (imu["yaw_rate_true"][1:] + imu["yaw_rate_true"][:-1]) * np.diff(t))])
    yaw += yaw_of(T[0]) - np.interp(times[0], t, yaw)
    vx, vy = imu["speed_true"] * np.cos(yaw), imu["speed_true"] * np.sin(yaw)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * np.diff(t))])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * np.diff(t))])
    x += T[0, 0, 3] - np.interp(times[0], t, x)
    y += T[0, 1, 3] - np.interp(times[0], t, y)
    err = np.hypot(np.interp(times, t, x) - T[:, 0, 3], np.interp(times, t, y) - T[:, 1, 3])
    assert err.max() < 0.05
    assert np.max(np.abs(np.interp(times, t, yaw) - np.unwrap(yaw_of(T)))) < np.radians(0.3)


def test_the_tiny_drives_move_and_turn(tiny_sim):
    train = tiny_sim.drives[0]
    st = train.trajectory.sample(train.instruments.t)
    assert st["speed"].max() > 3.0
    assert np.degrees(np.abs(st["yaw_rate"])).max() > 5.0
    assert set(train.frame_areas) == {"A"}
    assert set(tiny_sim.drives[1].frame_areas) == {"B"}


def test_streamed_frames_equal_the_written_scans(tiny_out, tiny_sim):
    out, _ = tiny_out
    frame = tiny_sim.render(1, 7)
    assert (frame.sequence, frame.index, frame.role, frame.area) == ("01", 7, "test", "B")
    on_disk = read_kitti_bin(out / "dataset" / "sequences" / "01" / "velodyne" / "000007.bin")
    np.testing.assert_array_equal(frame.points, on_disk)
    T = _lidar_poses(out / "dataset" / "sequences" / "01", out / "dataset" / "poses" / "01.txt")
    T0 = tiny_sim.drives[1].T_world_lidar[0]
    np.testing.assert_allclose(np.linalg.inv(T0) @ frame.T_world_lidar, T[7], atol=1e-6)
    assert frame.time_s == pytest.approx(np.loadtxt(out / "dataset" / "sequences" / "01" / "times.txt")[7])


@pytest.mark.slow
def test_a_rerun_is_incomplete_until_the_manifest_is_written(tiny_out, tmp_path, monkeypatch):
    out = tmp_path / "partial"
    sim = Simulation(make_preset("tiny", seed=3))
    write_kitti_dataset(sim, out)

    def boom(frame):
        if frame.index == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_kitti_dataset(sim, out, on_frame=boom)
    assert not (out / "manifest.json").exists()


def test_the_kitti_reader_reads_the_simulation(tiny_out):
    from lidarodom.sources.kitti import open_kitti

    out, manifest = tiny_out
    by_poses = open_kitti(out, labels="poses")
    by_imu = open_kitti(out, labels="imu-true")
    assert [s.name for s in by_poses] == ["00", "01"]
    for seq_p, seq_i, entry in zip(by_poses, by_imu, manifest["sequences"]):
        assert seq_p.role == entry["role"]
        assert "".join(seq_p.areas) == entry["frame_areas"]
        kept = np.arange(entry["n_frames"])
        a, b = seq_p.labels(kept), seq_i.labels(kept)
        assert np.max(np.abs(a.speed - b.speed)) < 0.02
        assert np.max(np.abs(a.yaw_rate - b.yaw_rate)) < np.radians(0.2)


def test_a_scan_written_in_place_replaces_a_longer_one(tmp_path):
    from lidarodom.sources.kitti import write_kitti_bin

    path = tmp_path / "000000.bin"
    write_kitti_bin(path, np.ones((50, 4), np.float32), atomic=False)
    short = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_kitti_bin(path, short, atomic=False)
    np.testing.assert_array_equal(read_kitti_bin(path), short)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000000.bin"]  # no temporary file beside it
