"""``lidarodom replay``: send a pcap's Velodyne packets to a UDP port at their recorded timing."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.live.replay_options import ReplayOptions


@cli.app.command("replay")
@options_from(ReplayOptions, plain=("loop",))
def replay_command(
    pcap: Path = typer.Argument(..., help="A classic libpcap file with Velodyne UDP packets."),
    **o,
) -> None:
    """Replay a recorded (or simulated) drive into `lidarodom live` on this machine.

    Ctrl-C or SIGTERM stops it within 50 ms.

    Example:

        lidarodom replay sim/dataset/sequences/00/velodyne.pcap --port 2368 --rate 1.0 --loop
    """
    from lidarodom.live.replay import PcapError, load_datagrams, plan_line, replay_datagrams, stats_line

    with cli.handle_errors():
        source_port = o.pop("source_port")
        datagrams = load_datagrams(pcap, port=None if source_port < 0 else source_port)
        if not datagrams:
            raise PcapError(f"{pcap}: no UDP datagrams to port {source_port} (see --source-port)")
    should_stop = cli.stop_signal()
    cli.show(plan_line(datagrams, **o))
    with cli.handle_errors():
        stats = replay_datagrams(datagrams, **o, should_stop=should_stop)
    cli.show(stats_line(stats))
