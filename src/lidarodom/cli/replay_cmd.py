"""``lidarodom replay``: send a pcap's Velodyne packets to a UDP port at their recorded timing."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

import lidarodom.cli.common as cli


@cli.app.command("replay")
def replay_command(
    pcap: Path = typer.Argument(..., help="A classic libpcap file with Velodyne UDP packets."),
    port: int = typer.Option(2368, min=1, max=65535, help="Destination UDP port."),
    host: str = typer.Option("127.0.0.1", help="Destination address (loopback by default)."),
    rate: float = typer.Option(1.0, help="Speed-up of the recorded timing; 0 = as fast as possible."),
    loop: bool = typer.Option(False, "--loop", help="Start over at the end until interrupted."),
    source_port: int = typer.Option(
        2368,
        min=-1,
        max=65535,
        help="Replay the recorded datagrams to this port (Velodyne data: 2368); -1 = every UDP datagram.",
    ),
) -> None:
    """Replay a recorded (or simulated) drive into `lidarodom live` on this machine.

    Ctrl-C or SIGTERM stops it within 50 ms.

    Example:

        lidarodom replay sim/dataset/sequences/00/velodyne.pcap --port 2368 --rate 1.0 --loop
    """
    from lidarodom.live.replay import PcapError, load_datagrams, plan_line, replay_datagrams, stats_line

    with cli.handle_errors():
        datagrams = load_datagrams(pcap, port=None if source_port < 0 else source_port)
        if not datagrams:
            raise PcapError(f"{pcap}: no UDP datagrams to port {source_port} (see --source-port)")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    cli.show(plan_line(datagrams, host=host, port=port, rate=rate, loop=loop))
    with cli.handle_errors():
        stats = replay_datagrams(datagrams, host=host, port=port, rate=rate, loop=loop, should_stop=stop.is_set)
    cli.show(stats_line(stats))
