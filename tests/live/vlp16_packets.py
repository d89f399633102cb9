"""A minimal VLP-16 packet encoder for the live tests (VLP-16 manual, single-return mode).

12 blocks x (0xFFEE, azimuth uint16 in 0.01 deg, 32 x (distance uint16 in 2 mm,
reflectivity uint8)), 4-byte timestamp in microseconds past the hour, factory bytes
0x37 (strongest return) 0x22 (VLP-16).  The scene is a straight street (ground,
walls at 8 m left and 10 m right with recesses) seen from a car driving along x at
``speed`` m/s; Velodyne azimuths run clockwise from the forward axis.
"""

from __future__ import annotations

import struct

import numpy as np

FIRING_US = 55.296  # one firing sequence (16 lasers)
PACKET_US = 24 * FIRING_US
LASER_ELEVATION_DEG = np.array([-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15], float)
LASER_HEIGHT_M = 1.8


def street_ranges(az_vel_deg: np.ndarray, x_offset_m: float) -> np.ndarray:
    """Ranges (n_firings, 16) [m] for Velodyne azimuths (clockwise) with the sensor at x = x_offset_m."""
    a = np.radians(-az_vel_deg)[:, None]  # our counter-clockwise azimuth
    e = np.radians(LASER_ELEVATION_DEG)[None, :]
    dx, dy, dz = np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e) * np.ones_like(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(dz < -1e-3, -LASER_HEIGHT_M / dz, np.inf)
        for wall_y in (8.0, -10.0):
            t = np.where(dy * np.sign(wall_y) > 1e-3, wall_y / dy, np.inf)
            x_hit = t * dx + x_offset_m
            recess = np.where(np.floor(x_hit / 5.0) % 2 == 0, 1.5, 0.0)
            r = np.minimum(r, t * (abs(wall_y) + recess) / abs(wall_y))
    return np.where(r < 100.0, r, 0.0)


def encode_packet(az_first_deg: float, az_step_deg: float, ranges: np.ndarray, stamp_us: int) -> bytes:
    """One 1206-byte packet of 24 firings (ranges (24, 16) [m], 0 = no return)."""
    out = bytearray()
    dist = np.clip(np.round(ranges / 0.002), 0, 65535).astype(int)
    for b in range(12):
        az = round((az_first_deg + 2 * b * az_step_deg) * 100) % 36000
        out += struct.pack("<HH", 0xEEFF, az)
        for f in (2 * b, 2 * b + 1):
            for ch in range(16):
                out += struct.pack("<HB", int(dist[f, ch]), 100)
    out += struct.pack("<IBB", int(stamp_us) % 3_600_000_000, 0x37, 0x22)
    assert len(out) == 1206
    return bytes(out)


def drive_packets(
    n_revolutions: float, *, speed: float = 10.0, rpm: float = 600.0, t0_s: float = 100.0, az0_deg: float = 123.4
) -> list[tuple[float, bytes]]:
    """(send time [s], payload) for a drive at constant ``speed`` along the street, in order."""
    deg_per_firing = rpm * 6.0 * FIRING_US * 1e-6
    n_packets = round(n_revolutions * 360.0 / (24 * deg_per_firing))
    packets = []
    for k in range(n_packets):
        t_first = t0_s + k * PACKET_US * 1e-6
        az = az0_deg + k * 24 * deg_per_firing + np.arange(24) * deg_per_firing
        ranges = street_ranges(az % 360.0, speed * (t_first - t0_s))
        payload = encode_packet(az[0] % 360.0, deg_per_firing, ranges, round(t_first * 1e6))
        packets.append((t_first + PACKET_US * 1e-6, payload))
    return packets


def write_pcap(path, datagrams, *, port: int = 2368) -> None:
    """A classic libpcap file (Ethernet / IPv4 / UDP to ``port``) holding ``datagrams`` (time, payload)."""
    with open(path, "wb") as fh:
        fh.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1))
        for stamp, payload in datagrams:
            udp = struct.pack("!HHHH", port, port, 8 + len(payload), 0) + payload
            ip = struct.pack(
                "!BBHHHBBH4s4s",
                0x45,
                0,
                20 + len(udp),
                0,
                0x4000,
                64,
                17,
                0,
                bytes([192, 168, 1, 201]),
                bytes([255, 255, 255, 255]),
            )
            frame = b"\xff" * 6 + b"\x60\x76\x88\x00\x00\x01" + b"\x08\x00" + ip + udp
            us = round(stamp * 1e6)
            fh.write(struct.pack("<IIII", us // 1_000_000, us % 1_000_000, len(frame), len(frame)) + frame)
