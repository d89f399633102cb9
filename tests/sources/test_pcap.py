"""Velodyne pcap source: a VLP-16 capture encoded from a known scan decodes back within 2 mm."""

from __future__ import annotations

import numpy as np
import pytest

from _synthetic import known_vlp16_scan
from lidarodom.data.build import build_store
from lidarodom.sources import SourceError, open_source

pytest.importorskip("velodyne_decoder")
from lidarodom.sim import pcap as sim_pcap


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
    with pytest.raises(SourceError, match="pass --gt CSV"):
        open_source(tmp_path / "drive.pcap", model="VLP16")
    with pytest.raises(SourceError, match="unknown Velodyne model"):
        open_source(tmp_path / "drive.pcap", model="VLP99")


def test_truncated_capture_is_an_error_naming_the_record(tmp_path):
    write_capture(tmp_path / "drive.pcap", 1824)
    data = (tmp_path / "drive.pcap").read_bytes()
    (tmp_path / "cut.pcap").write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(SourceError, match=r"cut.pcap: record \d+: .*cut off"):
        open_source(tmp_path / "cut.pcap", gt=tmp_path / "gt.csv", model="VLP16")


def _write_raw_pcap(path, records):
    """Classic libpcap of (time s, UDP port, payload) records in Ethernet/IPv4/UDP frames."""
    import struct

    with open(path, "wb") as fh:
        fh.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1))
        for t, port, payload in sorted(records, key=lambda r: r[0]):
            ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 28 + len(payload), 0, 0, 64, 17, 0, bytes(4), bytes(4))
            frame = bytes(12) + b"\x08\x00" + ip + struct.pack("!HHHH", port, port, 8 + len(payload), 0) + payload
            us = round(t * 1e6)
            fh.write(struct.pack("<IIII", us // 1_000_000, us % 1_000_000, len(frame), len(frame)) + frame)


def _position_packet(t_utc: float, speed_knots: float, course_deg: float) -> bytes:
    import datetime as dt

    d = dt.datetime.fromtimestamp(t_utc, dt.UTC)
    nmea = f"$GPRMC,{d:%H%M%S}.00,A,4916.45,N,00833.03,E,{speed_knots:.3f},{course_deg:.3f},{d:%d%m%y},,,A*00\r\n"
    payload = bytearray(512)
    payload[206 : 206 + len(nmea)] = nmea.encode()
    return bytes(payload)


def test_gprmc_ground_truth_from_position_packets(tmp_path):
    ranges, az, t, _ = known_vlp16_scan(3 * 1800 + 24)
    t0 = sim_pcap.PCAP_EPOCH_S + 1.0
    payloads, first = sim_pcap.encode_vlp16_packets(ranges, np.full(ranges.shape, 9, np.uint8), az, t + t0)
    records = [(f + 24 * 55.296e-6, 2368, p.tobytes()) for p, f in zip(payloads, first)]
    knots, course_rate = 20.0, 10.0  # 10.29 m/s, turning right at 10 deg/s
    for k in range(5):  # 1 Hz fixes, each repeated by several position packets
        for rep in range(3):
            tk = sim_pcap.PCAP_EPOCH_S + k
            records.append((tk + 0.05 * rep, 8308, _position_packet(tk, knots, 30.0 + course_rate * k)))
    _write_raw_pcap(tmp_path / "gps.pcap", records)
    (seq,) = open_source(tmp_path / "gps.pcap", gt="gprmc", model="VLP16")
    lab = seq.labels(np.arange(len(seq)))
    np.testing.assert_allclose(lab.speed, knots * 1852 / 3600, rtol=1e-6)
    np.testing.assert_allclose(lab.yaw_rate, -np.radians(course_rate), rtol=1e-6)
    assert lab.source == "gprmc"


def test_gprmc_sentences():
    from lidarodom.sources.nmea import parse_gprmc

    t, v, c = parse_gprmc("$GPRMC,123519.50,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A")
    import datetime as dt

    expected = dt.datetime(1994, 3, 23, 12, 35, 19, 500000, tzinfo=dt.UTC).timestamp()
    assert t == pytest.approx(expected) and v == pytest.approx(22.4 * 1852 / 3600) and c == 84.4
    assert parse_gprmc("$GPRMC,123519,V,,,,,,,230394,,*00") is None  # no fix
    assert parse_gprmc("$GPGGA,123519,4807.038,N") is None
