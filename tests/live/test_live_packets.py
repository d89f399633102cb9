"""PacketGate: validation reasons, duplicates, order, restarts, loss estimate, the hour mark."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from vlp16_packets import PACKET_US, encode_packet

from lidarodom.live import PacketGate, Verdict


def _packet(stamp_us: int, azimuth_deg: float = 10.0, mode: int = 0x37, model: int = 0x22) -> bytes:
    p = encode_packet(azimuth_deg, 0.2, np.full((24, 16), 5.0), stamp_us)
    return p[:1204] + bytes([mode, model])


def test_in_order_packets_are_accepted_and_counted():
    gate = PacketGate()
    verdicts = [gate.check(_packet(int(1e6 + k * PACKET_US), 10 + 4.8 * k)) for k in range(5)]
    assert verdicts == [Verdict.ACCEPT] * 5
    c = gate.counters.as_dict()
    assert c["received"] == c["accepted"] == 5 and c["dropped"] == c["lost"] == 0


def test_loss_is_estimated_from_the_gap_in_either_return_mode():
    for mode, period in ((0x37, PACKET_US), (0x39, PACKET_US / 2)):
        gate = PacketGate()
        gate.check(_packet(1_000_000, mode=mode))
        gate.check(_packet(int(1_000_000 + 4 * period), 30.0, mode=mode))  # three missing
        assert gate.counters.lost == 3


def test_duplicate_late_and_restart():
    gate = PacketGate()
    a, b = _packet(5_000_000), _packet(5_001_327, 10.4)
    assert gate.check(a) == Verdict.ACCEPT and gate.check(b) == Verdict.ACCEPT
    assert gate.check(a) == Verdict.DUPLICATE
    assert gate.check(_packet(4_999_000, 9.9)) == Verdict.REORDERED
    assert gate.check(_packet(1_000_000, 200.0)) == Verdict.RESTART  # 4 s back
    assert gate.check(_packet(1_001_327, 200.4)) == Verdict.ACCEPT
    assert gate.check(_packet(9_000_000, 3.0)) == Verdict.RESTART  # 8 s ahead: an outage
    c = gate.counters
    assert (c.duplicate, c.reordered, c.restarts, c.accepted) == (1, 1, 2, 5)


def test_the_hour_mark_is_a_small_step_forward():
    gate = PacketGate()
    gate.check(_packet(3_600_000_000 - 700))
    assert gate.check(_packet(627, 12.0)) == Verdict.ACCEPT
    assert gate.counters.restarts == 0 and gate.counters.lost == 0


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda p: p[:-1], "size"),
        (lambda p: p[:100] + b"\x00\x00" + p[102:], "block_flag"),
        (lambda p: p[:2] + struct.pack("<H", 40000) + p[4:], "azimuth"),
        (lambda p: p[:1200] + struct.pack("<I", 3_600_000_001) + p[1204:], "timestamp"),
        (lambda p: p[:1204] + b"\x37\x21", "factory_bytes"),  # an HDL-32E packet on a VLP-16 port
        (lambda p: p[:1204] + b"\x10\x22", "factory_bytes"),
    ],
)
def test_garbage_reasons(mutate, reason):
    gate = PacketGate()
    assert gate.check(mutate(_packet(1_000_000))) == Verdict.GARBAGE
    assert gate.counters.garbage_reasons == {reason: 1}


def test_other_sensors_and_unknown_names():
    assert PacketGate("hdl32e").check(_packet(1_000_000, model=0x21)) == Verdict.ACCEPT
    with pytest.raises(ValueError, match="unknown sensor"):
        PacketGate("ouster")
