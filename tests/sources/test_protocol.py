"""Every registered reader's sequences follow the one protocol of ``lidarodom.sources.base.Sequence``.

One tiny recording of each format the tests can make, with known ground truth: each
sequence has the declared members with their types, frames read back as ``Frame``, the
default or its own ``labels()`` gives the known speed and yaw rate, and opened scans only
it gives NaN labels with source ``none``.
"""

from __future__ import annotations

import importlib
import json
import pickle
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from _synthetic import expected_pose_labels, synthetic_scan, write_kitti_sequence, write_manifest
from lidarodom.sources import FORMATS, Frame, Sequence, TransitionLabels, open_source
from lidarodom.sources.streams import GroundTruthStream


def _helper(module: str, name: str):
    """A fixture writer of another source test module (imported here so that it skips with its extra)."""
    return getattr(importlib.import_module(f"sources.{module}"), name)


# -- one tiny recording per format: (open(truth) -> sequences, known speed m/s, known yaw rate rad/s)


def _kitti(tmp: Path):
    write_kitti_sequence(tmp, "00", n=5, speed=10.0, yaw_rate=0.2)
    write_manifest(tmp, {"00": {"role": "test", "areas": "AABBB"}})
    speed, yaw = expected_pose_labels(0.1, 10.0, 0.2)
    return (lambda truth: open_source(tmp, labels="poses") if truth else open_source(tmp, truth=False)), speed, yaw


def _kitti_raw(tmp: Path):
    drive = _helper("test_pcd_raw", "_write_raw_drive")(tmp, n=4)
    return (lambda truth: open_source(drive.parent, truth=truth)), 6.0, 0.25


def _pcd(tmp: Path):
    pytest.importorskip("pypcd4")
    from lidarodom.sources.pcd import write_pcd

    folder = tmp / "drive"
    folder.mkdir()
    for k in range(3):
        write_pcd(folder / f"{k:04d}.pcd", synthetic_scan(k))
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")
    _helper("test_pcd_raw", "_write_gt")(folder / "gt.csv", 0.5)
    return (lambda truth: open_source(folder, truth=truth)), 5.0, -0.2


def _pcap(tmp: Path):
    pytest.importorskip("velodyne_decoder")
    _helper("test_pcap", "write_capture")(tmp / "drive.pcap", 3 * 1800 + 24)
    _helper("test_pcap", "write_gt")(tmp / "gt.csv")

    def opened(truth: bool) -> list:
        if truth:
            return open_source(tmp / "drive.pcap", gt=tmp / "gt.csv", model="VLP16")
        return open_source(tmp / "drive.pcap", model="VLP16", truth=False)

    return opened, 4.0, 0.1


def _rosbag(kind: str):
    def make(tmp: Path):
        pytest.importorskip("rosbags")
        bag = _helper("test_rosbag", "write_bag")(tmp / ("drive.bag" if kind == "ros1" else "drive"), kind)
        return (lambda truth: open_source(bag, truth=truth)), 7.5, 0.4

    return make


class _StandInSim:
    """The two things SimSequence asks of a simulation: its drives and a frame's points."""

    drives = [SimpleNamespace(config=SimpleNamespace(sequence="00"), sensor=SimpleNamespace(name="vlp16"))]

    def render(self, index: int, frame: int, *, cast_mask=None) -> SimpleNamespace:
        return SimpleNamespace(points=synthetic_scan(frame))


def _sim(tmp: Path):
    from lidarodom.sim.to_store import SimSequence

    seq_dir = tmp / "side" / "dataset" / "sequences" / "00"
    seq_dir.mkdir(parents=True)
    (seq_dir / "times.txt").write_text("0.1\n0.2\n0.3\n0.4\n")
    t = np.arange(0.0, 0.5, 0.01)
    rows = np.stack([t, np.full_like(t, 8.0), np.full_like(t, -0.3), np.full_like(t, 8.0), np.full_like(t, -0.3)], 1)
    header = "t,speed,yaw_rate,speed_true,yaw_rate_true"
    np.savetxt(seq_dir / "imu.csv", rows, delimiter=",", header=header, comments="", fmt="%.6f")
    manifest = {"sensor": "vlp16", "sequences": [{"sequence": "00", "role": "train", "frame_areas": "AAAB"}]}
    return (lambda truth: [SimSequence(_StandInSim(), 0, seq_dir, manifest, truth=truth)]), 8.0, -0.3


RECORDINGS = {
    "kitti": _kitti,
    "kitti-raw": _kitti_raw,
    "pcap": _pcap,
    "rosbag (ROS 1)": _rosbag("ros1"),
    "rosbag (sqlite3)": _rosbag("sqlite3"),
    "rosbag (mcap)": _rosbag("mcap"),
    "pcd": _pcd,
    "sim": _sim,
}


def test_every_registered_format_has_a_recording_here():
    assert {name.split(" ")[0] for name in RECORDINGS} == set(FORMATS)


# -- the protocol


def _check_members(seq: Sequence, fmt: str) -> None:
    n = len(seq)
    assert isinstance(seq, Sequence) and seq.format == fmt
    assert isinstance(seq.name, str) and seq.name and Path(seq.path).exists()
    assert seq.times.dtype == np.float64 and seq.times.shape == (n,) and (np.diff(seq.times) > 0).all()
    assert seq.frame_numbers.dtype == np.int64 and len(np.unique(seq.frame_numbers)) == n
    assert seq.sequential is (fmt == "pcap")  # only a pcap decodes in order
    assert seq.times_file is None or Path(seq.times_file).is_file()
    assert seq.stream is None or isinstance(seq.stream, GroundTruthStream)
    assert isinstance(seq.warnings, list) and isinstance(seq.skipped, dict)
    assert isinstance(seq.role, str) and isinstance(seq.sensor, str) and isinstance(seq.time_reference, str)
    assert seq.areas is None or len(seq.areas) == n
    json.dumps([seq.tags(), seq.key_options()])  # stored with the sequence
    assert isinstance(seq.fingerprint(), str)


def _check_frames(seq: Sequence) -> None:
    n = len(seq)
    for i in (0, n - 1, -1):
        frame = seq[i]
        assert isinstance(frame, Frame)
        assert frame.points.dtype == np.float32 and frame.points.ndim == 2 and frame.points.shape[1] >= 3
        assert frame.t == seq.times[i] and frame.frame == seq.frame_numbers[i]
    with pytest.raises(IndexError):
        seq[n]


@pytest.mark.parametrize("recording", list(RECORDINGS))
def test_a_sequence_follows_the_protocol_and_labels_its_known_motion(tmp_path, recording):
    opened, speed, yaw = RECORDINGS[recording](tmp_path)
    fmt = recording.split(" ")[0]
    for seq in opened(True):
        _check_members(seq, fmt)
        _check_frames(seq)
        n = len(seq)
        labels = seq.labels(np.arange(n))
        assert isinstance(labels, TransitionLabels) and labels.source != "none"
        np.testing.assert_allclose(labels.speed, speed, rtol=1e-6)
        np.testing.assert_allclose(labels.yaw_rate, yaw, rtol=1e-6, atol=1e-9)
        assert seq.labels(np.array([0, n - 1])).speed.shape == (1,)  # the transition between kept frames
        assert seq.labels(np.arange(1)).speed.shape == (0,)


@pytest.mark.parametrize("recording", list(RECORDINGS))
def test_scans_only_it_follows_the_protocol_with_nan_labels(tmp_path, recording):
    opened, _, _ = RECORDINGS[recording](tmp_path)
    fmt = recording.split(" ")[0]
    for seq in opened(False):
        _check_members(seq, fmt)
        _check_frames(seq)
        assert seq.truth is False and seq.stream is None
        labels = seq.labels(list(range(len(seq))))  # any sequence of indices, as the build passes arrays
        assert labels.source == "none" and labels.speed.shape == (len(seq) - 1,)
        assert np.isnan(labels.speed).all() and np.isnan(labels.yaw_rate).all()


@pytest.mark.parametrize("recording", [r for r in RECORDINGS if r != "sim"])  # the stand-in sim is no module's
def test_a_sequence_pickles_for_a_process_pool_and_reads_the_same(tmp_path, recording):
    opened, _, _ = RECORDINGS[recording](tmp_path)
    (seq, *_) = opened(True)
    again = pickle.loads(pickle.dumps(seq))
    np.testing.assert_array_equal(again[1].points, seq[1].points)
    np.testing.assert_array_equal(again.labels(np.arange(len(seq))).speed, seq.labels(np.arange(len(seq))).speed)


def test_a_reader_without_a_stream_says_it_must_override_labels(tmp_path):
    class Bare(Sequence):
        format, name, path = "bare", "bare", tmp_path
        times, frame_numbers = np.array([0.0, 0.1]), np.array([0, 1])

        def read_points(self, i: int) -> np.ndarray:
            return synthetic_scan(i)

    with pytest.raises(ValueError, match="Bare has no ground-truth stream; a reader whose labels come from elsewhere"):
        Bare().labels(np.arange(2))


def test_a_simulated_frame_reads_as_a_reader_frame():
    from lidarodom.sim.simulate import SimFrame

    points = synthetic_scan(0)
    sim = SimFrame("00", 7, "train", "A", 0.7, points, np.eye(4), 10.0, 0.1, sweep=None)
    assert sim.t == sim.time_s == 0.7 and sim.frame == sim.index == 7 and sim.points is points
    assert {"points", "t", "frame"} == set(Frame.__dataclass_fields__)  # the names it shares
