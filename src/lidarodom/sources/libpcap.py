"""The one libpcap reader: ``build`` (``sources.pcap``) and ``replay`` (``live.replay``) both use it.

Classic libpcap files (microsecond or nanosecond, either byte order) with Ethernet
(optionally VLAN-tagged), Linux cooked (SLL), raw IPv4 or BSD loopback framing.
IPv4/UDP datagrams are kept, optionally to one destination port; fragments are
skipped.  A file cut off mid-record is an error naming the record (dpkt, by
contrast, stops quietly), so ``build`` and ``replay`` agree on what a truncated
capture is.  pcapng and unknown link types are errors that say so.
"""

from __future__ import annotations

import itertools
import os
import struct
from collections.abc import Iterator
from pathlib import Path

from lidarodom.sources.base import SourceError

__all__ = ["PcapError", "check_pcap_header", "iter_udp_datagrams"]

_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
_LINK_ETHERNET, _LINK_NULL, _LINK_RAW, _LINK_SLL, _LINK_IPV4 = 1, 0, 101, 113, 228
_LINKS = (_LINK_ETHERNET, _LINK_NULL, _LINK_RAW, _LINK_SLL, _LINK_IPV4)
_MAX_RECORD = 1 << 18  # 256 KiB: a larger "record length" is corruption, not a frame


class PcapError(SourceError):
    """Not a readable classic pcap file (or a capture cut off); the message names the file and record."""


def check_pcap_header(path: str | os.PathLike) -> tuple[str, float, int]:
    """(byte order, tick [s], link type) of a classic pcap file; PcapError when it is not one."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            header = fh.read(24)
    except IsADirectoryError:
        raise PcapError(f"{path}: is a folder, not a pcap file") from None
    return _parse_header(path, header)


def _parse_header(path: Path, header: bytes) -> tuple[str, float, int]:
    if header[:4] == b"\x0a\x0d\x0d\x0a":
        raise PcapError(f"{path}: pcapng is not supported; convert it: editcap -F pcap IN OUT")
    if len(header) < 24:
        raise PcapError(f"{path}: not a pcap file ({len(header)} bytes, shorter than a pcap header)")
    if header[:4] not in _MAGIC:
        raise PcapError(f"{path}: not a pcap file (magic {header[:4].hex()}, expected a libpcap magic number)")
    order, tick = _MAGIC[header[:4]]
    linktype = struct.unpack(order + "I", header[20:24])[0] & 0x0FFFFFFF
    if linktype not in _LINKS:
        raise PcapError(f"{path}: unsupported pcap link type {linktype} (Ethernet, SLL, raw IPv4, loopback are read)")
    return order, tick, linktype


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
    return 4 if frame[:4] in (b"\x02\x00\x00\x00", b"\x00\x00\x00\x02") else None  # BSD loopback


def _udp(linktype: int, frame: bytes, port: int | None) -> bytes | None:
    ip = _ip_offset(linktype, frame)
    if ip is None or len(frame) < ip + 28 or frame[ip] >> 4 != 4 or frame[ip + 9] != 17:
        return None
    if struct.unpack_from("!H", frame, ip + 6)[0] & 0x3FFF:  # more-fragments flag or an offset
        return None
    udp = ip + (frame[ip] & 0x0F) * 4
    if len(frame) < udp + 8:
        return None
    dst, length = struct.unpack_from("!2xHH", frame, udp)
    if port is not None and dst != port:
        return None
    return frame[udp + 8 : udp + max(length, 8)]


def iter_udp_datagrams(path: str | os.PathLike, *, port: int | None = None) -> Iterator[tuple[int, float, bytes]]:
    """(record index, capture time [s], UDP payload) of each datagram to ``port`` (None: any), in file order."""
    path = Path(path)
    with open(path, "rb") as fh:
        order, tick, linktype = _parse_header(path, fh.read(24))
        record = struct.Struct(order + "IIII")
        for k in itertools.count():
            head = fh.read(16)
            if not head:
                return
            if len(head) < 16:
                raise PcapError(f"{path}: record {k}: truncated record header; the capture is cut off")
            sec, frac, incl, _ = record.unpack(head)
            if incl > _MAX_RECORD:
                raise PcapError(f"{path}: record {k}: length {incl} bytes is not plausible; the file is corrupt")
            frame = fh.read(incl)
            if len(frame) < incl:
                raise PcapError(f"{path}: record {k}: {len(frame)} of {incl} bytes; the capture is cut off")
            payload = _udp(linktype, frame, port)
            if payload is not None:
                yield k, sec + frac * tick, payload
