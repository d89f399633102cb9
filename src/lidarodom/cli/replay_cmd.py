"""``lidarodom replay``: send a pcap's Velodyne packets to a UDP port at their recorded timing."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from lidarodom.cli.app import app, console, handle_errors


@app.command("replay")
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
    from lidarodom.live.replay import PcapError, load_datagrams, replay_datagrams

    with handle_errors():
        datagrams = load_datagrams(pcap, port=None if source_port < 0 else source_port)
        if not datagrams:
            raise PcapError(f"{pcap}: no UDP datagrams to port {source_port} (see --source-port)")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    span = datagrams[-1][0] - datagrams[0][0]
    console.print(
        f"replaying {len(datagrams):,} packets ({span:.1f} s recorded) to {host}:{port} at rate {rate:g}"
        f"{' in a loop' if loop else ''}"
    )
    with handle_errors():
        stats = replay_datagrams(datagrams, host=host, port=port, rate=rate, loop=loop, should_stop=stop.is_set)
    console.print(
        f"sent {stats.sent:,} packets in {stats.elapsed_s:.2f} s ({stats.loops} pass(es)), "
        f"{stats.late} more than 10 ms late"
    )
