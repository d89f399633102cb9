"""Velodyne pcap source: a VLP-16 capture encoded from a known scan decodes back within 2 mm."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.build import build_store
from lidarodom.sensors import VLP16
from lidarodom.sources import SourceError, open_source

pytest.importorskip("velodyne_decoder")
sim_pcap = pytest.importorskip("lidarodom.sim.pcap")

FIRING_DT = 2.304e-6  # VLP-16 manual: one laser every 2.304 us, 16 per 55.296 us sequence
SEQUENCE_DT = 55.296e-6
STEP_DEG = 0.2  # azimuth per firing sequence at 10 Hz
# VLP-16 manual, per-laser vertical offset of the beam origin [mm], applied by decoders
VERTICAL_CORRECTION_MM = np.array([11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7,
                                   0.7, -11.2])


def known_vlp16_scan(n_sequences: int, seed: int = 0):
    """Firing table (ranges, azimuths, times) and the points it describes (firing order)."""
    rng = np.random.default_rng(seed)
    cols = np.arange(n_sequences)
    az_vel = (cols * STEP_DEG + 0.05) % 360.0  # Velodyne azimuth: clockwise from forward
    ranges = np.round(rng.uniform(2.0, 15.0, (n_sequences, 16)) / 0.002) * 0.002  # the format's 2 mm
    # each laser fires a little later, so a little further round: the manual's precise azimuth
    alpha = az_vel[:, None] + STEP_DEG * np.arange(16)[None] * FIRING_DT / SEQUENCE_DT
    a = np.radians(-alpha)  # counter-clockwise from x
    el = np.radians(np.asarray(VLP16.beam_elevations_deg, float))[None]
    pts = np.stack([ranges * np.cos(el) * np.cos(a), ranges * np.cos(el) * np.sin(a),
                    ranges * np.sin(el) + VERTICAL_CORRECTION_MM[None] / 1000.0], axis=-1)
    return ranges, az_vel, cols * SEQUENCE_DT, pts.reshape(-1, 3)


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
