"""What ``lidarodom replay`` shows, as plain lines: known answers."""

from __future__ import annotations

from lidarodom.live.replay import ReplayStats, plan_line, stats_line


def test_the_plan_and_the_stats() -> None:
    datagrams = [(0.0, b""), (2.5, b"")]
    line = plan_line(datagrams, host="127.0.0.1", port=2368, rate=1.0, loop=True)
    assert line == "replaying 2 packets (2.5 s recorded) to 127.0.0.1:2368 at rate 1 in a loop"
    stats = ReplayStats(sent=1234, loops=1, late=0, elapsed_s=2.5)
    assert stats_line(stats) == "sent 1,234 packets in 2.50 s (1 pass(es)), 0 more than 10 ms late"
