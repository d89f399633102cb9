"""VLP-16 packets: the byte layout, and a round trip through velodyne-decoder."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from lidarodom.sim.pcap import (
    DECODER_CUT_ANGLE_DEG,
    PAYLOAD_BYTES,
    PCAP_EPOCH_S,
    encode_vlp16_packets,
    write_vlp16_pcap,
)


def test_packet_layout():
    rng = np.random.default_rng(0)
    n = 48
    ranges = rng.uniform(1, 90, (n, 16)).astype(np.float32)
    ranges[0, 3] = 0.0
    refl = rng.integers(0, 255, (n, 16)).astype(np.uint8)
    az = (12.34 + 0.2 * np.arange(n)) % 360
    times = 1234.5 + np.arange(n) * 55.3e-6
    payloads, first = encode_vlp16_packets(ranges, refl, az, times)
    assert payloads.shape == (2, PAYLOAD_BYTES)
    p = payloads[0].tobytes()
    for b in range(12):
        block = p[100 * b : 100 * (b + 1)]
        assert block[:2] == b"\xff\xee"
        assert struct.unpack("<H", block[2:4])[0] == round(az[2 * b] * 100) % 36000
        for k in range(32):
            dist, r8 = struct.unpack("<HB", block[4 + 3 * k : 7 + 3 * k])
            firing, ch = 2 * b + k // 16, k % 16
            assert dist == round(ranges[firing, ch] / 0.002)
            assert r8 == refl[firing, ch]
    assert struct.unpack("<I", p[1200:1204])[0] == round(1234.5e6) % 3_600_000_000
    assert p[1204:] == b"\x37\x22"
    assert first[1] == pytest.approx(times[24])


def test_pcap_file_structure(tiny_sim, tmp_path):
    frames = [tiny_sim.render(0, k) for k in range(2)]
    path = tmp_path / "v.pcap"
    n = write_vlp16_pcap(path, [f.sweep for f in frames])
    assert n == 2 * 1800 // 24
    data = path.read_bytes()
    assert struct.unpack("<IHH", data[:8]) == (0xA1B2C3D4, 2, 4)
    assert struct.unpack("<I", data[20:24])[0] == 1  # Ethernet
    rec = data[24:]
    incl = struct.unpack("<I", rec[8:12])[0]
    assert incl == 14 + 20 + 8 + PAYLOAD_BYTES
    assert len(data) == 24 + n * (16 + incl)
    frame = rec[16 : 16 + incl]
    assert frame[12:14] == b"\x08\x00" and frame[23] == 17  # IPv4, UDP
    assert struct.unpack("!HH", frame[34:38]) == (2368, 2368)
    stamps = [struct.unpack("<II", rec[k * (16 + incl) : k * (16 + incl) + 8]) for k in range(n)]
    t = np.array([s + u * 1e-6 for s, u in stamps])
    assert np.all(np.diff(t) > 0) and np.median(np.diff(t)) == pytest.approx(0.1 / 75, rel=0.02)


def test_round_trip_through_velodyne_decoder(tiny_sim, tmp_path):
    vd = pytest.importorskip("velodyne_decoder")
    frames = [tiny_sim.render(0, k) for k in range(3)]
    path = tmp_path / "v.pcap"
    write_vlp16_pcap(path, [f.sweep for f in frames])
    config = vd.Config(model=vd.Model.VLP16, min_range=0.0, max_range=300.0)
    config.cut_angle = DECODER_CUT_ANGLE_DEG
    scans = list(vd.read_pcap(str(path), config))
    # One decoded scan per simulated revolution, stamped at the scan time (end of sweep).
    assert [len(pc) for _, pc in scans] == [len(f.points) for f in frames]
    np.testing.assert_allclose([st.host - PCAP_EPOCH_S for st, _ in scans], [f.time_s for f in frames], atol=1e-4)
    decoded = np.vstack([pc for _, pc in scans])
    ours = np.vstack([f.points for f in frames])
    r_dec, r_ours = np.linalg.norm(decoded[:, :3], axis=1), np.linalg.norm(ours[:, :3], axis=1)
    assert np.abs(r_dec - r_ours).max() < 0.002
    assert np.abs(decoded[:, 2] - ours[:, 2]).max() < 0.002
    # Packets carry block azimuths in 0.01 degree and the decoder rounds each laser's azimuth
    # to 0.01 degree (its sin/cos tables), while the simulated firing azimuths are continuous.
    d_az = np.angle(np.exp(1j * (np.arctan2(decoded[:, 1], decoded[:, 0]) - np.arctan2(ours[:, 1], ours[:, 0]))))
    assert np.degrees(np.abs(d_az)).max() < 0.0101
    near = r_ours < 11.0  # where 0.01 degree is under 2 mm, the points agree within 2 mm
    assert near.sum() > 1000
    assert np.abs(decoded[near, :3] - ours[near, :3]).max() < 0.002
    np.testing.assert_array_equal(decoded[:, 3], np.round(ours[:, 3] * 255))
