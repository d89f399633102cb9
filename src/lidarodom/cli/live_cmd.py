"""``lidarodom live``: speed and yaw rate from a Velodyne's UDP stream, one JSON line per scan."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import typer
from rich.markup import escape

from lidarodom.cli.app import app, err_console, fail


class _StatusLine:
    """Scans/s, estimates and dropped packets since the last line (stderr)."""

    def __init__(self, pipeline, receiver) -> None:
        self.pipeline, self.receiver = pipeline, receiver
        self._last_time, self._last_scans = time.monotonic(), 0

    def __call__(self) -> None:
        now, status = time.monotonic(), self.pipeline.status()
        scans = status["scans"]["scans"]
        rate = (scans - self._last_scans) / max(now - self._last_time, 1e-9)
        self._last_time, self._last_scans = now, scans
        p = status["packets"]
        err_console.print(
            f"{rate:5.1f} scans/s · {status['scans']['estimates']} estimates · packets "
            f"{p['received']:,} received, {p['dropped'] + self.receiver.overflow} dropped "
            f"(garbage {p['garbage']}, duplicate {p['duplicate']}, reordered {p['reordered']}, "
            f"overflow {self.receiver.overflow}), {p['lost']} lost, {p['restarts']} restarts",
            highlight=False,
        )


def _summary(pipeline, receiver) -> dict:
    status = pipeline.status()
    status["packets"]["overflow"] = receiver.overflow
    status["packets"]["dropped"] += receiver.overflow
    return status


@app.command("live")
def live_command(
    model: Path = typer.Argument(..., help="A checkpoint (.pt) or a graph from `lidarodom export` (.onnx)."),
    port: int = typer.Option(2368, help="UDP port of the Velodyne data packets."),
    host: str = typer.Option("0.0.0.0", help="Address to listen on (the sensor's network interface)."),
    sensor: str = typer.Option("vlp16", help="Sensor: vlp16, puck-hires, hdl32e, vlp32c."),
    out: Path = typer.Option(None, "--out", "-o", help="Write the JSON lines here (default: stdout)."),
    backend: str = typer.Option("onnx-int8", help="For a .pt checkpoint: torch, onnx or onnx-int8."),
    cut_angle: float = typer.Option(
        None,
        help="Velodyne azimuth [deg] where revolutions are cut (default: where "
        "the stream starts); 178 for the simulator's pcaps.",
    ),
    duration: float = typer.Option(0.0, help="Stop after this many seconds (0 = until Ctrl-C/SIGTERM)."),
    status_every: float = typer.Option(1.0, help="Seconds between status lines on stderr (0 = none)."),
    summary: Path = typer.Option(None, help="Write the final counters (what was dropped and why) as JSON."),
    cache: bool = typer.Option(
        True,
        help="For a .pt checkpoint and an ONNX backend: keep the exported graph beside the checkpoint "
        "(best.pt.onnx-int8-<hash>.onnx) and reuse it while the checkpoint is unchanged.",
    ),
    realtime_priority: int = typer.Option(
        0,
        help="Run under SCHED_FIFO at this priority (1-99; 0 = normal): "
        "the latency tail on a busy machine is other processes taking the core.",
    ),
) -> None:
    """Receive Velodyne packets, assemble revolutions, and print one estimate per scan as a JSON line.

    Each line: sensor_time [s], speed_kmh, yaw_rate_dps (positive = left turn), latency_ms (from the
    packet that completed the scan to the estimate), dt [s] and points.  Ctrl-C or SIGTERM stops it
    within 0.2 s and prints the counters of dropped, duplicate, reordered and lost packets.

    Example:

        lidarodom live paper.int8.onnx --port 2368 --out estimates.jsonl
    """
    from lidarodom.inference.predictor import Predictor
    from lidarodom.live import LivePipeline, UdpReceiver, estimate_record, run_live
    from lidarodom.live.realtime import freeze_gc, set_realtime_priority

    try:
        if realtime_priority:  # before the receiver starts its thread: threads inherit the policy
            set_realtime_priority(realtime_priority)
        predictor = Predictor.load(model, backend=backend, cache=cache)
        pipeline = LivePipeline(predictor, sensor=sensor, cut_angle_deg=cut_angle)
        receiver = UdpReceiver(host, port)
    except (ImportError, ValueError, FileNotFoundError, OSError) as exc:
        raise fail(escape(str(exc))) from None  # rich would eat "[onnx]"
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    deadline = time.monotonic() + duration if duration > 0 else float("inf")
    sink = open(out, "w", encoding="utf-8") if out else sys.stdout  # noqa: SIM115 - closed in the finally below

    def emit(item) -> None:
        sink.write(json.dumps(estimate_record(item)) + "\n")
        sink.flush()  # one line per scan, visible to a consumer at once

    graph = ""
    if predictor.cached_graph is not None:
        graph = f", {'cached' if predictor.cache_hit else 'exported to'} {predictor.cached_graph.name}"
    err_console.print(
        f"listening on {receiver.address[0]}:{receiver.port} ({sensor}, {predictor.backend}{graph})", highlight=False
    )
    freeze_gc()  # everything loaded now lives for the whole run: a full collection here took 284 ms
    try:
        run_live(
            pipeline,
            receiver,
            emit=emit,
            should_stop=lambda: stop.is_set() or time.monotonic() > deadline,
            on_tick=_StatusLine(pipeline, receiver) if status_every > 0 else None,
            tick_s=status_every or 1.0,
        )
    finally:
        receiver.close()
        if out:
            sink.close()
    final = _summary(pipeline, receiver)
    if summary:
        summary.write_text(json.dumps(final, indent=2))
    err_console.print(f"stopped: {json.dumps(final)}", highlight=False)
    _exit_now_if_standalone()


def _exit_now_if_standalone() -> None:
    """Skip the interpreter's teardown when this process is ``lidarodom live`` itself.

    Everything is closed and flushed by now; unloading torch alone takes 0.3-1.2 s
    here, which would break the promise to stop within a second of Ctrl-C/SIGTERM.
    Inside another program (tests calling the app in-process) it returns normally.
    """
    if os.path.basename(sys.argv[0]) in ("lidarodom", "__main__.py") and "live" in sys.argv[1:]:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
