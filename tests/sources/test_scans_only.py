"""Scans only (``truth=False``): every reader lists and reads the scans without opening its ground truth.

Non-reading is proved with an audit hook that records the path of every ``open`` event
(the tests run as root, so unreadable files would prove nothing); a bag's ground truth
lives inside the bag, so there the proof is that no ground-truth message is read or
deserialised.  Each check also runs the labelled reader under the same hook, so a hook
that saw nothing cannot pass for a reader that opened nothing.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from _synthetic import write_kitti_sequence, write_manifest
from lidarodom.sources import TRUTH_OPTIONS, SourceError, open_source

# -- the audit hook: installed once (hooks cannot be removed), recording only inside opened_paths()

_OPENED: list[Path] = []
_RECORDING = [False]


def _audit(event: str, args: tuple) -> None:
    if _RECORDING[0] and event == "open" and isinstance(args[0], (str, bytes, os.PathLike)):
        _OPENED.append(Path(os.fsdecode(args[0])).absolute())


sys.addaudithook(_audit)


@contextlib.contextmanager
def opened_paths() -> Iterator[list[Path]]:
    """The paths of every file opened (by Python, numpy, csv, sqlite's Python side...) inside the block."""
    _OPENED.clear()
    _RECORDING[0] = True
    try:
        yield _OPENED
    finally:
        _RECORDING[0] = False


def _touches(seen: list[Path], truth: Path) -> list[Path]:
    """The recorded paths that are the ground-truth file ``truth`` or lie in the ground-truth folder ``truth``."""
    truth = truth.absolute()
    return [p for p in seen if p == truth or p.is_relative_to(truth)]


def _read_all(sequences: list) -> list[list]:
    """Every frame of every sequence, in order, as the build reads them."""
    return [[seq[i] for i in range(len(seq))] for seq in sequences]


def _check_scans_only(
    with_truth: Callable[[], list], scans_only: Callable[[], list], truth_files: list[Path], scan_file: Path | None
) -> list:
    """Open both ways under the hook; the scans-only one never opens ``truth_files`` and reads the same scans."""
    with opened_paths() as seen:
        labelled = with_truth()
        ref_frames = _read_all(labelled)
    for truth in truth_files:  # the hook sees the labelled reader read its ground truth
        assert _touches(seen, truth), f"the labelled reader did not open {truth}: the hook proves nothing"
    with opened_paths() as seen:
        got = scans_only()
        frames = _read_all(got)
    for truth in truth_files:
        assert not _touches(seen, truth), f"truth=False opened {_touches(seen, truth)}"
    if scan_file is not None:
        assert _touches(seen, scan_file), "the hook saw no scan read"
    assert [s.name for s in got] == [s.name for s in labelled]
    for seq, ref, fs, rfs in zip(got, labelled, frames, ref_frames):
        assert seq.truth is False and ref.truth is True
        np.testing.assert_array_equal(seq.times, ref.times)
        np.testing.assert_array_equal(seq.frame_numbers, ref.frame_numbers)
        assert (seq.sensor, seq.role, seq.time_reference) == (ref.sensor, ref.role, ref.time_reference)
        for f, r in zip(fs, rfs):
            np.testing.assert_array_equal(f.points, r.points)
            assert (f.t, f.frame) == (r.t, r.frame)
        _assert_no_labels(seq)
        assert seq.key_options() != ref.key_options()  # a scans-only store key never equals a labelled one
        assert "label_source_file" not in seq.tags()
    return got


def _assert_no_labels(seq) -> None:
    lab = seq.labels(np.arange(len(seq)))
    assert lab.source == "none" and lab.speed.shape == lab.yaw_rate.shape == (len(seq) - 1,)
    assert np.isnan(lab.speed).all() and np.isnan(lab.yaw_rate).all()
    assert seq.labels(np.arange(1)).speed.shape == (0,)


def _test_helper(module: str, name: str):
    """A fixture writer of another source test module (imported here so it skips with its extra)."""
    return getattr(importlib.import_module(f"sources.{module}"), name)


# -- KITTI odometry (and the simulator's KITTI layout)


def test_kitti_with_imu_and_poses_opens_neither(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "00", n=5, imu=True)
    write_manifest(tmp_path, {"00": {"role": "test", "areas": "ABBAA"}})
    truth = [seq_dir / "imu.csv", tmp_path / "dataset" / "poses" / "00.txt"]
    got = _check_scans_only(
        lambda: open_source(tmp_path, labels="poses"),  # reads poses (and calib.txt)
        lambda: open_source(tmp_path, truth=False),
        truth[1:],
        seq_dir / "velodyne" / "000002.bin",
    )
    with opened_paths() as seen:
        open_source(tmp_path)  # auto: the IMU
    assert _touches(seen, truth[0])
    (seq,) = got
    assert seq.role == "test" and list(seq.areas) == list("ABBAA")  # the manifest is no ground truth
    assert seq.key_options() == {"labels": "none"}
    with opened_paths() as seen:
        _read_all(open_source(tmp_path, truth=False))
    assert not any(_touches(seen, t) for t in truth)
    assert seq_dir / "imu.csv" not in seq.fingerprint_files()  # the key never depends on unread truth
    assert seq_dir / "times.txt" in seq.fingerprint_files()


def test_real_kitti_mini_scans_only(kitti_mini):
    _check_scans_only(
        lambda: open_source(kitti_mini, sequences=["07"]),
        lambda: open_source(kitti_mini, sequences=["07"], truth=False),
        [kitti_mini / "dataset" / "poses" / "07.txt"],
        kitti_mini / "dataset" / "sequences" / "07" / "velodyne" / "000000.bin",
    )


def test_a_scans_only_kitti_folder_opens_only_without_truth(tmp_path):
    seq_dir = write_kitti_sequence(tmp_path, "07", n=4)
    shutil.rmtree(tmp_path / "dataset" / "poses")  # velodyne/, times.txt, calib.txt: nothing else
    with pytest.raises(SourceError, match=r"sequences/07: labels from poses but no poses/07.txt or poses\*.txt found"):
        open_source(tmp_path)
    (seq,) = open_source(tmp_path, truth=False)
    assert len(seq) == 4 and seq[3].points.shape[1] == 4
    _assert_no_labels(seq)
    (seq_dir / "calib.txt").unlink()  # calib.txt only serves the poses
    (seq,) = open_source(seq_dir, "kitti", truth=False)
    assert len(seq) == 4


# -- KITTI raw, PCD, pcap, bags, the simulator


def test_kitti_raw_never_opens_oxts(tmp_path):
    drive = _test_helper("test_pcd_raw", "_write_raw_drive")(tmp_path, n=4)
    _check_scans_only(
        lambda: open_source(drive.parent),
        lambda: open_source(drive.parent, truth=False),
        [drive / "oxts"],
        drive / "velodyne_points" / "data" / "0000000001.bin",
    )
    shutil.rmtree(drive / "oxts")  # scans only: a drive without OXTS reads
    (seq,) = open_source(drive, truth=False)
    assert len(seq) == 4 and seq.key_options() == {"time": "sync", "labels": "none"}


def test_pcd_folder_never_opens_gt_csv(tmp_path):
    pytest.importorskip("pypcd4")
    from _synthetic import synthetic_scan
    from lidarodom.sources.pcd import write_pcd

    folder = tmp_path / "drive"
    folder.mkdir()
    for k in range(3):
        write_pcd(folder / f"{k:04d}.pcd", synthetic_scan(k))
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")
    _test_helper("test_pcd_raw", "_write_gt")(folder / "gt.csv", 0.5)
    _check_scans_only(
        lambda: open_source(folder), lambda: open_source(folder, truth=False), [folder / "gt.csv"], folder / "0001.pcd"
    )
    (folder / "gt.csv").unlink()
    (seq,) = open_source(folder, truth=False)
    assert len(seq) == 3


def test_pcap_never_opens_the_gt_csv_nor_parses_gprmc(tmp_path, monkeypatch):
    pytest.importorskip("velodyne_decoder")
    from _synthetic import known_vlp16_scan
    from lidarodom.sim import pcap as sim_pcap
    from lidarodom.sources import pcap

    write_raw, position = (_test_helper("test_pcap", n) for n in ("_write_raw_pcap", "_position_packet"))
    ranges, az, t, _ = known_vlp16_scan(2 * 1800 + 24)
    t0 = sim_pcap.PCAP_EPOCH_S + 1.0
    payloads, first = sim_pcap.encode_vlp16_packets(ranges, np.full(ranges.shape, 9, np.uint8), az, t + t0)
    records = [(f + 24 * 55.296e-6, 2368, p.tobytes()) for p, f in zip(payloads, first)]
    records += [(sim_pcap.PCAP_EPOCH_S + k, 8308, position(sim_pcap.PCAP_EPOCH_S + k, 20.0, 30.0)) for k in range(3)]
    capture, gt = tmp_path / "gps.pcap", tmp_path / "gt.csv"
    write_raw(capture, records)
    _test_helper("test_pcap", "write_gt")(gt)
    parsed: list[str] = []
    real_parse = pcap.parse_gprmc
    monkeypatch.setattr(pcap, "parse_gprmc", lambda s: parsed.append(s) or real_parse(s))
    (ref,) = open_source(capture, gt="gprmc", model="VLP16")
    assert parsed and ref.labels(np.arange(len(ref))).source == "gprmc"  # the patch sees GPRMC parsed

    def scans_only() -> list:
        parsed.clear()
        return open_source(capture, model="VLP16", truth=False)

    # no scan_file: velodyne-decoder opens the capture in C++, out of the hook's sight
    _check_scans_only(lambda: open_source(capture, gt=gt, model="VLP16"), scans_only, [gt], None)
    assert not parsed  # listed and every frame read, and not one GNSS sentence parsed
    (seq,) = open_source(capture, model="VLP16", truth=False)
    assert seq.key_options() == {"model": "VLP16", "clock": "host", "labels": "none"}


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_rosbag_never_reads_a_ground_truth_message(tmp_path, monkeypatch, kind):
    write_bag = _test_helper("test_rosbag", "write_bag")
    from rosbags.highlevel import AnyReader

    bag = write_bag(tmp_path / ("drive.bag" if kind == "ros1" else "drive"), kind)
    topics, types = [], []
    messages, deserialize = AnyReader.messages, AnyReader.deserialize

    def recording_messages(self, connections=(), **kw):
        topics.extend(c.topic for c in connections)
        return messages(self, connections=connections, **kw)

    def recording_deserialize(self, raw, msgtype):
        types.append(msgtype)
        return deserialize(self, raw, msgtype)

    monkeypatch.setattr(AnyReader, "messages", recording_messages)
    monkeypatch.setattr(AnyReader, "deserialize", recording_deserialize)
    (ref,) = open_source(bag)
    _read_all([ref])
    assert "/vehicle/twist" in topics and "geometry_msgs/msg/TwistStamped" in types  # the patch sees them
    topics.clear(), types.clear()
    _check_scans_only(lambda: [ref], lambda: open_source(bag, truth=False), [], None)
    assert set(topics) == {"/velodyne_points"} and set(types) == {"sensor_msgs/msg/PointCloud2"}
    (seq,) = open_source(bag, truth=False)
    assert seq.gt_topic is None and seq.key_options() == {"scan_topic": "/velodyne_points", "labels": "none"}


@pytest.mark.slow
def test_a_streamed_simulation_never_opens_imu_csv(tmp_path):
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset
    from lidarodom.sim.to_store import open_sim

    write_kitti_dataset(Simulation(make_preset("tiny", seed=3)), tmp_path, scans=False)
    got = _check_scans_only(
        lambda: open_sim(tmp_path, sequences=["01"]),
        lambda: open_sim(tmp_path, sequences=["01"], truth=False),
        [tmp_path / "dataset" / "sequences" / "01" / "imu.csv"],
        None,  # scans are rendered, not read
    )
    assert got[0].role == "test" and set(got[0].areas) == {"B"} and got[0].key_options() == {"labels": "none"}


# -- options that only concern the ground truth


def _open_with(fmt: str, path: Path, **opts):
    if fmt == "sim":
        from lidarodom.sim.to_store import open_sim

        return open_sim(path, truth=False, **opts)
    return open_source(path, fmt, truth=False, **opts)


TRUTH_VALUES = {
    "labels": "poses",
    "poses": "p.txt",
    "gt": "gt.csv",
    "gt_time_offset_s": 5.0,
    "gt_topic": "/vehicle/twist",
    "yaw_topic": "/imu",
}


@pytest.mark.parametrize(("fmt", "option"), [(f, o) for f, opts in TRUTH_OPTIONS.items() for o in opts])
def test_a_truth_option_without_truth_is_an_error_naming_it(tmp_path, fmt, option):
    value = "imu-true" if (fmt, option) == ("sim", "labels") else TRUTH_VALUES[option]
    # refused before the recording is looked at (a pcap is not decoded first): no recording is needed
    with pytest.raises(SourceError, match=rf"absent: option {option}={value!r} selects ground truth.*truth=False"):
        _open_with(fmt, tmp_path / "absent", **{option: value})


def test_absent_or_default_truth_options_are_fine(tmp_path):
    write_kitti_sequence(tmp_path, "00", n=2)
    (seq,) = open_source(tmp_path, truth=False, labels="auto", poses=None)
    assert seq.key_options() == {"labels": "none"}


# -- predict never opens the truth


def _tiny_checkpoint(path: Path) -> Path:
    """The small untrained model of tests/inference/test_recording.py (cheap: seconds, not minutes)."""
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.models import create_model
    from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    state = model.state_dict()
    save_checkpoint(
        Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8.0, 0.0], [4.0, 0.2], state), path
    )
    return path


@pytest.mark.slow  # torch and a model: about 3 s
def test_predict_reads_a_scans_only_folder_and_truth_false_never_opens_the_truth(tmp_path):
    from lidarodom.inference import Predictor
    from lidarodom.inference.recording import predict_recording

    predictor = Predictor.load(_tiny_checkpoint(tmp_path / "model.pt"))
    scans_only = tmp_path / "scans"
    write_kitti_sequence(scans_only, "07", n=4)
    shutil.rmtree(scans_only / "dataset" / "poses")
    run = predict_recording(scans_only, predictor, check_rows=False)
    assert run.frames == 4 and len(run.rows) == 3 and not run.skipped
    labelled = tmp_path / "labelled"
    seq_dir = write_kitti_sequence(labelled, "00", n=4, imu=True)
    with opened_paths() as seen:
        run = predict_recording(labelled, Predictor.load(tmp_path / "model.pt"), check_rows=False, truth=False)
    assert len(run.rows) == 3
    # truth=False (what adapt relies on): the estimates never open the recording's truth; predict's
    # own truth columns come from a separate pass (inference/recording_truth.py)
    assert not _touches(seen, seq_dir / "imu.csv") and not _touches(seen, labelled / "dataset" / "poses")
