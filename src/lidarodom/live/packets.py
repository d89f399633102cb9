"""Velodyne data packets: validation, ordering, and the counters of what was dropped and why.

A data packet (VLP-16 manual, section 9) is 1206 bytes: 12 blocks of 100 bytes
(flag 0xFFEE, azimuth uint16 in 0.01 degree, 32 x 3 bytes of returns), a uint32
timestamp in microseconds past the hour (of the packet's first firing), and two
factory bytes (return mode, sensor model).  :class:`PacketGate` decides for each
datagram whether the stream decoder may see it:

* ``garbage``: wrong size, a block flag that is not 0xFFEE, an azimuth >= 360
  degrees, a timestamp past the hour, or factory bytes of another sensor;
* ``duplicate``: the same timestamp and azimuth as one of the recent packets;
* ``reordered``: older than the newest accepted packet (by less than
  ``restart_after_s``); the decoder assembles revolutions by azimuth, so a late
  packet would cut a revolution in two: it is dropped;
* a ``restart``: the timestamp jumps back by more than ``restart_after_s`` (a
  sensor reboot or a replay that looped) or forward by more than that (a long
  outage): the packet is accepted and the caller starts a new sequence.

Lost packets are estimated from timestamp gaps (``lost``), against the packet
period of the sensor's return mode.
"""

from __future__ import annotations

import struct
from collections import deque
from dataclasses import asdict, dataclass, field

from lidarodom.sensors import packet_sensors

__all__ = ["PACKET_BYTES", "PacketCounters", "PacketGate", "Verdict", "packet_stamp_us"]

PACKET_BYTES = 1206
BLOCKS = 12
BLOCK_BYTES = 100
BLOCK_FLAG = b"\xff\xee"
HOUR_US = 3_600_000_000
RETURN_MODES = {0x37: 1, 0x38: 1, 0x39: 2}  # strongest, last, dual (dual sends each firing twice)
_STAMP = struct.Struct("<I")


class Verdict:
    ACCEPT = "accept"
    RESTART = "restart"  # accepted; the stream starts over
    GARBAGE = "garbage"
    DUPLICATE = "duplicate"
    REORDERED = "reordered"


@dataclass
class PacketCounters:
    """What happened to the datagrams (the JSON status shows all of them)."""

    received: int = 0
    accepted: int = 0
    garbage: int = 0
    duplicate: int = 0
    reordered: int = 0
    restarts: int = 0
    lost: int = 0  # estimated from timestamp gaps, never received
    garbage_reasons: dict[str, int] = field(default_factory=dict)

    @property
    def dropped(self) -> int:
        """Datagrams received but not decoded."""
        return self.garbage + self.duplicate + self.reordered

    def as_dict(self) -> dict:
        out = asdict(self)
        out["dropped"] = self.dropped
        return out


def packet_stamp_us(payload: bytes) -> int:
    """The packet's timestamp, microseconds past the hour."""
    return _STAMP.unpack_from(payload, BLOCKS * BLOCK_BYTES)[0]


def _garbage_reason(payload: bytes, models: tuple[int, ...]) -> str | None:
    if len(payload) != PACKET_BYTES:
        return "size"
    for b in range(BLOCKS):
        offset = b * BLOCK_BYTES
        if payload[offset : offset + 2] != BLOCK_FLAG:
            return "block_flag"
        if payload[offset + 2] | (payload[offset + 3] << 8) >= 36000:
            return "azimuth"
    if packet_stamp_us(payload) >= HOUR_US:
        return "timestamp"
    if payload[1204] not in RETURN_MODES or payload[1205] not in models:
        return "factory_bytes"
    return None


class PacketGate:
    """Validates datagrams and keeps them in timestamp order (see the module docstring)."""

    def __init__(self, sensor: str = "vlp16", *, restart_after_s: float = 1.0, history: int = 64) -> None:
        known = packet_sensors()
        if sensor not in known:
            raise ValueError(f"unknown sensor {sensor!r}; known: {', '.join(known)}")
        packets = known[sensor].packets
        self.models = packets.factory_bytes  # factory byte 2 (manual 9.3.1.6): the sensor model
        self.single_return_period_us = packets.firing_us * packets.firings_per_packet
        self.restart_after_us = restart_after_s * 1e6
        self.counters = PacketCounters()
        self._recent: deque[tuple[int, bytes]] = deque(maxlen=history)
        self._recent_keys: set[tuple[int, bytes]] = set()
        self._last_us: int | None = None

    def check(self, payload: bytes) -> str:
        """The :class:`Verdict` for one datagram; updates the counters."""
        c = self.counters
        c.received += 1
        reason = _garbage_reason(payload, self.models)
        if reason is not None:
            c.garbage += 1
            c.garbage_reasons[reason] = c.garbage_reasons.get(reason, 0) + 1
            return Verdict.GARBAGE
        stamp = packet_stamp_us(payload)
        key = (stamp, bytes(payload[2:4]))
        if key in self._recent_keys:
            c.duplicate += 1
            return Verdict.DUPLICATE
        verdict = self._order(stamp, payload[1204])
        if verdict == Verdict.REORDERED:
            c.reordered += 1
            return verdict
        self._remember(key)
        c.accepted += 1
        return verdict

    def _order(self, stamp: int, mode: int) -> str:
        if self._last_us is None:
            self._last_us = stamp
            return Verdict.ACCEPT
        step = (stamp - self._last_us) % HOUR_US
        if step > HOUR_US // 2:
            step -= HOUR_US  # a step back (or forward across the hour mark)
        if step <= 0 and -step < self.restart_after_us:
            return Verdict.REORDERED
        self._last_us = stamp
        if abs(step) >= self.restart_after_us:
            self.counters.restarts += 1
            self._recent.clear()
            self._recent_keys.clear()
            return Verdict.RESTART
        period = self.single_return_period_us / RETURN_MODES[mode]
        missing = round(step / period) - 1
        if missing > 0:
            self.counters.lost += missing
        return Verdict.ACCEPT

    def _remember(self, key: tuple[int, bytes]) -> None:
        if len(self._recent) == self._recent.maxlen:
            self._recent_keys.discard(self._recent[0])
        self._recent.append(key)
        self._recent_keys.add(key)
