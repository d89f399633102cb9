"""Velodyne pcap source: a VLP-16 capture encoded from a known scan decodes back within 2 mm."""

from __future__ import annotations

import numpy as np
import pytest

from _synthetic import known_vlp16_scan

from lidarodom.build import build_store
from lidarodom.sources import SourceError, open_source

pytest.importorskip("velodyne_decoder")
sim_pcap = pytest.importorskip("lidarodom.sim.pcap")

def write_capture(path, n_sequences: int):
    ranges, az, t, pts = known_vlp16_scan(n_sequences)
    payloads, first = sim_pcap.encode_vlp16_packets(ranges, np.full(ranges.shape, 100, np.uint8), az, t)
    writer = sim_pcap.Vlp16PcapWriter(path)
    writer.write_packets(payloads, first)
    writer.close()
    return pts[: len(payloads) * 24 * 16]


def write_gt(path):
    t = sim_pcap.PCAP_EPOCH_S + np.arange(-0.1, 0.6, 0.01)
    rows = np.stack([t, np.full_like(t, 4.0), np.full_like(t, 0.1)], axis=1)
    np.savetxt(path, rows, delimiter=",", header="t,speed,yaw_rate", comments="", fmt="%.6f")


def test_vlp16_capture_round_trip_within_2mm(tmp_path):
    expected = write_capture(tmp_path / "drive.pcap", 3 * 1800 + 24)
    write_gt(tmp_path / "gt.csv")
    (seq,) = open_source(tmp_path / "drive.pcap", gt=tmp_path / "gt.csv", model="VLP16")
    assert len(seq) == 3
    np.testing.assert_allclose(np.diff(seq.times), 0.1, atol=2e-3)
    decoded = np.concatenate([seq[i].points for i in range(len(seq))])
    assert decoded.shape == (len(expected), 4)
    err = np.linalg.norm(decoded[:, :3] - expected, axis=1)
    assert err.max() < 0.002, err.max()
    np.testing.assert_array_equal(seq[1].points, seq[1].points)  # random access restarts the stream
    (rep,) = build_store([seq], tmp_path / "s", workers=1)
    assert rep.stored == 3 and rep.pairs == 2 and rep.label_source == "csv"


def test_corrupted_capture_is_an_error_naming_the_file(tmp_path):
    (tmp_path / "junk.pcap").write_bytes(b"\x00" * 1000)
    with pytest.raises(SourceError, match="junk.pcap"):
        open_source(tmp_path / "junk.pcap", gt=tmp_path / "gt.csv", model="VLP16")
    write_capture(tmp_path / "drive.pcap", 1824)
    with pytest.raises(SourceError, match="pass gt=CSV"):
        open_source(tmp_path / "drive.pcap", model="VLP16")
    with pytest.raises(SourceError, match="unknown Velodyne model"):
        open_source(tmp_path / "drive.pcap", model="VLP99")


def test_truncated_capture_is_an_error_naming_the_record(tmp_path):
    write_capture(tmp_path / "drive.pcap", 1824)
    data = (tmp_path / "drive.pcap").read_bytes()
    (tmp_path / "cut.pcap").write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(SourceError, match=r"cut.pcap: record \d+: .*cut off"):
        open_source(tmp_path / "cut.pcap", gt=tmp_path / "gt.csv", model="VLP16")
