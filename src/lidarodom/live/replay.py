"""Replay a pcap's Velodyne datagrams over UDP at their recorded timing (times ``rate``).

The pcap is read by :mod:`lidarodom.sources.libpcap`, the reader ``lidarodom build``
uses too: classic libpcap (microsecond or nanosecond, either byte order) with Ethernet
(optionally VLAN-tagged), Linux cooked (SLL), raw IPv4 or BSD loopback framing,
IPv4/UDP datagrams to one destination port.  Fragmented datagrams are skipped; pcapng,
unknown link types and a capture cut off mid-record are errors.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from lidarodom.sources.libpcap import PcapError, iter_udp_datagrams

__all__ = ["PcapError", "ReplayStats", "load_datagrams", "plan_line", "read_pcap_udp", "replay_datagrams", "stats_line"]


def read_pcap_udp(path: str | os.PathLike, *, port: int | None = 2368) -> Iterator[tuple[float, bytes]]:
    """(capture time [s], UDP payload) of every datagram to ``port`` (None: any port), in file order.

    The shared reader (:mod:`lidarodom.sources.libpcap`): a capture cut off mid-record is a
    :class:`PcapError`, as it is for ``lidarodom build``.
    """
    for _k, stamp, payload in iter_udp_datagrams(path, port=port):
        yield stamp, payload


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


def plan_line(datagrams: list[tuple[float, bytes]], *, host: str, port: int, rate: float, loop: bool) -> str:
    """What a replay is about to send, and where."""
    span = datagrams[-1][0] - datagrams[0][0]
    where = f"{host}:{port} at rate {rate:g}{' in a loop' if loop else ''}"
    return f"replaying {len(datagrams):,} packets ({span:.1f} s recorded) to {where}"


def stats_line(stats: ReplayStats) -> str:
    """What a replay sent, and how many datagrams went out late."""
    passes = f"{stats.loops} pass(es)"
    return f"sent {stats.sent:,} packets in {stats.elapsed_s:.2f} s ({passes}), {stats.late} more than 10 ms late"
