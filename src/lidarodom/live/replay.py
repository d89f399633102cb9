"""Replay a pcap's Velodyne datagrams over UDP at their recorded timing (times ``rate``).

The reader handles classic libpcap files (microsecond or nanosecond, either byte
order) with Ethernet (optionally VLAN-tagged), Linux cooked (SLL), raw IPv4 or
BSD loopback framing, and keeps IPv4/UDP datagrams to one destination port.
Fragmented datagrams and pcapng are not supported (say so, not silently skipped).
"""

from __future__ import annotations

import os
import socket
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["PcapError", "ReplayStats", "load_datagrams", "read_pcap_udp", "replay_datagrams"]

_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
_LINK_ETHERNET, _LINK_NULL, _LINK_RAW, _LINK_SLL, _LINK_IPV4 = 1, 0, 101, 113, 228


class PcapError(ValueError):
    """Not a readable classic pcap file."""


def _ip_offset(linktype: int, frame: bytes) -> int | None:
    """Where the IPv4 header starts in a frame, or None when the frame is not IPv4."""
    if linktype == _LINK_ETHERNET:
        offset, ethertype = 14, frame[12:14]
        while ethertype in (b"\x81\x00", b"\x88\xa8") and len(frame) >= offset + 4:  # VLAN tags
            ethertype, offset = frame[offset + 2 : offset + 4], offset + 4
        return offset if ethertype == b"\x08\x00" else None
    if linktype == _LINK_SLL:
        return 16 if frame[14:16] == b"\x08\x00" else None
    if linktype in (_LINK_RAW, _LINK_IPV4):
        return 0
    if linktype == _LINK_NULL:
        return 4 if frame[:4] in (b"\x02\x00\x00\x00", b"\x00\x00\x00\x02") else None
    raise PcapError(f"unsupported pcap link type {linktype}")


def _udp_payload(linktype: int, frame: bytes, port: int | None) -> bytes | None:
    ip = _ip_offset(linktype, frame)
    if ip is None or len(frame) < ip + 28 or frame[ip] >> 4 != 4 or frame[ip + 9] != 17:
        return None
    if struct.unpack_from("!H", frame, ip + 6)[0] & 0x3FFF:  # more-fragments flag or an offset
        return None
    udp = ip + (frame[ip] & 0x0F) * 4
    dst, length = struct.unpack_from("!2xHH", frame, udp)
    if port is not None and dst != port:
        return None
    return frame[udp + 8 : udp + length]


def read_pcap_udp(path: str | os.PathLike, *, port: int | None = 2368) -> Iterator[tuple[float, bytes]]:
    """(capture time [s], UDP payload) of every datagram to ``port`` (None: any port), in file order."""
    with open(path, "rb") as fh:
        header = fh.read(24)
        if len(header) < 24:
            raise PcapError(f"{path}: too short for a pcap file")
        if header[:4] == b"\x0a\x0d\x0d\x0a":
            raise PcapError(f"{path}: pcapng is not supported; convert it: editcap -F pcap IN OUT")
        if header[:4] not in _MAGIC:
            raise PcapError(f"{path}: not a pcap file (magic {header[:4].hex()})")
        order, tick = _MAGIC[header[:4]]
        linktype = struct.unpack(order + "I", header[20:24])[0] & 0x0FFFFFFF
        record = struct.Struct(order + "IIII")
        while True:
            head = fh.read(16)
            if len(head) < 16:
                return
            sec, frac, incl, _ = record.unpack(head)
            frame = fh.read(incl)
            if len(frame) < incl:
                return  # a truncated last record (capture cut off)
            payload = _udp_payload(linktype, frame, port)
            if payload is not None:
                yield sec + frac * tick, payload


@dataclass
class ReplayStats:
    sent: int = 0
    loops: int = 0
    late: int = 0  # datagrams sent more than 10 ms after their scheduled time
    elapsed_s: float = 0.0


def replay_datagrams(
    datagrams: list[tuple[float, bytes]],
    *,
    host: str = "127.0.0.1",
    port: int = 2368,
    rate: float = 1.0,
    loop: bool = False,
    should_stop: Callable[[], bool] = lambda: False,
) -> ReplayStats:
    """Send ``datagrams`` (time, payload) to ``host:port`` at their recorded timing divided by ``rate``.

    ``rate`` 0 sends as fast as possible (a burst).  With ``loop`` it starts over
    (the receiver sees the timestamps jump back: a sensor restart) until
    ``should_stop()``.  Sleeps in slices of at most 50 ms, so a stop is prompt.
    """
    if not datagrams:
        raise ValueError("nothing to replay (no datagrams to that port)")
    if rate < 0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    stats = ReplayStats()
    t_first = datagrams[0][0]
    start = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        while not should_stop():
            stats.loops += 1
            loop_start = time.monotonic()
            for stamp, payload in datagrams:
                if rate > 0 and not _wait_until(loop_start + (stamp - t_first) / rate, should_stop, stats):
                    break
                if should_stop():
                    break
                sock.sendto(payload, (host, port))
                stats.sent += 1
            if not loop:
                break
    stats.elapsed_s = time.monotonic() - start
    return stats


def _wait_until(deadline: float, should_stop: Callable[[], bool], stats: ReplayStats) -> bool:
    """Sleep until ``deadline`` (monotonic); False when asked to stop meanwhile."""
    while True:
        now = time.monotonic()
        if now >= deadline:
            if now - deadline > 0.01:
                stats.late += 1
            return True
        if should_stop():
            return False
        time.sleep(min(deadline - now, 0.05))


def load_datagrams(path: str | os.PathLike, *, port: int | None = 2368) -> list[tuple[float, bytes]]:
    """All datagrams of a pcap in memory (a VLP-16 minute is ~55 MB)."""
    return list(read_pcap_udp(Path(path), port=port))
