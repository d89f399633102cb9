"""Velodyne VLP-16 data packets and a classic libpcap writer.

Packet layout (VLP-16 user manual, "single return" mode), 1206 bytes of UDP
payload sent to port 2368: 12 data blocks of 100 bytes, each ``0xFFEE``, the
azimuth of its first firing in 0.01 degree (uint16), then 2 firing sequences x
16 channels of (distance uint16 in 2 mm units, reflectivity uint8); then a
4-byte timestamp (microseconds past the hour, first firing of the packet) and
the factory bytes 0x37 (strongest return) and 0x22 (VLP-16).  All little-endian.

The Velodyne azimuth runs clockwise from the sensor's forward axis, so a point
at our (counter-clockwise) azimuth a has Velodyne azimuth (360 - a) mod 360.
Each packet is wrapped in Ethernet / IPv4 / UDP from 192.168.1.201 and stamped
in the pcap record with the time its last firing ends.

Revolutions start behind the sensor (Velodyne azimuth 180 degrees plus the
random phase), so the last packet of each one spans about 175.2-180 degrees:
decode with velodyne-decoder's ``cut_angle`` = :data:`DECODER_CUT_ANGLE_DEG`
(degrees) and its scans are exactly the simulated frames, stamped (host time)
at the simulated scan times plus :data:`PCAP_EPOCH_S`.

The firing rate is the same at any rotation rate, so a revolution is 75 packets at
10 Hz and 150 at 5 Hz; at 20 Hz it is 37.5, which a writer of whole revolutions cannot
send: :func:`check_pcap_rate` refuses such a drive.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from lidarodom.io_utils import AtomicFile
from lidarodom.sensors import SensorModel
from lidarodom.sim.lidar import VLP16_SEQUENCE_DT_S, LidarSweep, n_columns

__all__ = [
    "DECODER_CUT_ANGLE_DEG",
    "PAYLOAD_BYTES",
    "PCAP_EPOCH_S",
    "VLP16_PORT",
    "Vlp16PcapWriter",
    "check_pcap_rate",
    "encode_vlp16_packets",
    "write_vlp16_pcap",
]

VLP16_PORT = 2368
PAYLOAD_BYTES = 1206
FIRINGS_PER_PACKET = 24  # 12 blocks x 2 firing sequences
PCAP_EPOCH_S = 1_767_225_600  # 2026-01-01T00:00:00Z: drive time 0 in the pcap clock
DECODER_CUT_ANGLE_DEG = 178.0  # inside the last packet of every simulated revolution

_BLOCK = np.dtype([("flag", "<u2"), ("azimuth", "<u2"), ("ch", [("dist", "<u2"), ("refl", "u1")], (32,))])
_PACKET = np.dtype([("blocks", _BLOCK, (12,)), ("stamp", "<u4"), ("mode", "u1"), ("model", "u1")])
assert _PACKET.itemsize == PAYLOAD_BYTES


def encode_vlp16_packets(
    ranges_m: np.ndarray,
    reflectivity: np.ndarray,
    azimuth_deg: np.ndarray,
    times_s: np.ndarray,
    distance_unit_m: float = 0.002,
) -> tuple[np.ndarray, np.ndarray]:
    """Pack firing columns into VLP-16 payloads.

    ``ranges_m`` and ``reflectivity`` are (n_firings, 16) in channel (firing)
    order, 0 = no return; ``azimuth_deg`` (n_firings,) is the Velodyne azimuth
    (clockwise) of each firing's first laser, ``times_s`` its time.  Columns
    beyond a multiple of 24 are dropped (a real sensor sends them in the next
    packet).  Returns (payloads uint8 (n_packets, 1206), first-firing times (n_packets,)).
    """
    ranges_m = np.asarray(ranges_m)
    if ranges_m.ndim != 2 or ranges_m.shape[1] != 16:
        raise ValueError(f"ranges: expected (n_firings, 16), got {ranges_m.shape}")
    n_packets = len(ranges_m) // FIRINGS_PER_PACKET
    n = n_packets * FIRINGS_PER_PACKET
    dist = np.clip(np.round(ranges_m[:n] / distance_unit_m), 0, 65535).astype("<u2")
    pk = np.zeros(n_packets, _PACKET)
    blocks = pk["blocks"]
    blocks["flag"] = 0xEEFF  # bytes FF EE
    az = np.round(np.asarray(azimuth_deg[:n:2], float) * 100.0).astype(np.int64) % 36000
    blocks["azimuth"] = az.reshape(n_packets, 12)
    # Block b holds firings 2b and 2b+1: channels 0-15, then 0-15 again.
    blocks["ch"]["dist"] = dist.reshape(n_packets, 12, 32)
    blocks["ch"]["refl"] = np.asarray(reflectivity[:n], np.uint8).reshape(n_packets, 12, 32)
    first = np.asarray(times_s[:n:FIRINGS_PER_PACKET], float)
    pk["stamp"] = (np.round(first * 1e6).astype(np.int64) % 3_600_000_000).astype("<u4")
    pk["mode"], pk["model"] = 0x37, 0x22
    return pk.view(np.uint8).reshape(n_packets, PAYLOAD_BYTES), first


def check_pcap_rate(sensor: SensorModel, where: str) -> None:
    """ValueError unless a revolution of ``sensor`` fills whole packets (a VLP-16 at 5 or 10 Hz, not 20)."""
    n = n_columns(sensor)
    if n % FIRINGS_PER_PACKET:
        raise ValueError(
            f"--pcap: {where} turns at {sensor.rotation_hz:g} Hz, {n} firings a revolution, i.e. "
            f"{n / FIRINGS_PER_PACKET:g} packets of {FIRINGS_PER_PACKET}: the pcap writer sends whole revolutions "
            "and would drop firings at every seam. Write pcaps of drives at 5 or 10 Hz, or leave --pcap out"
        )


def _udp_header_template() -> bytes:
    eth = bytes.fromhex("ffffffffffff607688000001") + b"\x08\x00"
    total = 20 + 8 + PAYLOAD_BYTES
    ip = struct.pack(
        "!BBHHHBBH4s4s", 0x45, 0, total, 0, 0x4000, 64, 17, 0, bytes([192, 168, 1, 201]), bytes([255, 255, 255, 255])
    )
    csum = _ip_checksum(ip)
    ip = ip[:10] + struct.pack("!H", csum) + ip[12:]
    udp = struct.pack("!HHHH", VLP16_PORT, VLP16_PORT, 8 + PAYLOAD_BYTES, 0)
    return eth + ip + udp


def _ip_checksum(header: bytes) -> int:
    words = np.frombuffer(header, ">u2").astype(np.uint32)
    s = int(words.sum())
    while s >> 16:
        s = (s & 0xFFFF) + (s >> 16)
    return (~s) & 0xFFFF


_HEADERS = _udp_header_template()
_FRAME_BYTES = len(_HEADERS) + PAYLOAD_BYTES


class Vlp16PcapWriter:
    """Streams VLP-16 packets into a pcap file (temp file, renamed on :meth:`close`)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._out = AtomicFile(self.path)  # renamed onto path by close()
        self._fh = self._out.file
        self._fh.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1))
        self.n_packets = 0

    def write_packets(self, payloads: np.ndarray, first_times_s: np.ndarray) -> None:
        # The packet leaves once its 24 firings are done.
        sent = PCAP_EPOCH_S + np.asarray(first_times_s, float) + FIRINGS_PER_PACKET * VLP16_SEQUENCE_DT_S
        us = np.round(sent * 1e6).astype(np.int64)
        rec = np.zeros(
            len(payloads),
            [
                ("sec", "<u4"),
                ("usec", "<u4"),
                ("incl", "<u4"),
                ("orig", "<u4"),
                ("hdr", "u1", (len(_HEADERS),)),
                ("data", "u1", (PAYLOAD_BYTES,)),
            ],
        )
        rec["sec"], rec["usec"] = us // 1_000_000, us % 1_000_000
        rec["incl"] = rec["orig"] = _FRAME_BYTES
        rec["hdr"] = np.frombuffer(_HEADERS, np.uint8)
        rec["data"] = payloads
        self._fh.write(rec.tobytes())
        self.n_packets += len(payloads)

    def write_sweep(self, sweep: LidarSweep) -> None:
        """All packets of one simulated VLP-16 revolution."""
        az_vel = (-np.degrees(sweep.azimuth_rad[:, 0])) % 360.0
        payloads, first = encode_vlp16_packets(sweep.ranges_m, sweep.reflectivity, az_vel, sweep.column_times)
        self.write_packets(payloads, first)

    def close(self) -> None:
        self._out.commit()

    def discard(self) -> None:
        """Give up: the temporary file goes, ``path`` is left as it was."""
        self._out.discard()


def write_vlp16_pcap(path: str | os.PathLike, sweeps: Iterable[LidarSweep]) -> int:
    """Write the revolutions ``sweeps`` as one pcap file; returns the number of packets."""
    writer = Vlp16PcapWriter(path)
    try:
        for sw in sweeps:
            writer.write_sweep(sw)
    finally:
        writer.close()
    return writer.n_packets
