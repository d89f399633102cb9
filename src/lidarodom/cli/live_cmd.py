"""``lidarodom live``: speed and yaw rate from a Velodyne's UDP stream, one JSON line per scan."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import typer
from rich.markup import escape

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import build, options_from
from lidarodom.cli.options import ROS_OPTIONS, mcap_options, user_sigma
from lidarodom.live.session import LiveConfig

# the fields whose flag is not --kebab-case of their name (a bool's flag given is a plain flag)
_FLAGS = {"cut_angle_deg": "--cut-angle", "duration_s": "--duration", "status_every_s": "--status-every"}
_FLAGS["filtered"] = "--filter"
PLAIN = ("view", "any_sensor", "force")


@cli.app.command("live")
@ROS_OPTIONS
@options_from(LiveConfig, exclude=("model", "mcap_options", "sigma"), flags=_FLAGS, short={"out": "-o"}, plain=PLAIN)
def live_command(
    model: Path = typer.Argument(..., help="A checkpoint (.pt) or a graph from `lidarodom export` (.onnx)."),
    quiet: bool = cli.QUIET_OPTION,
    **options,
) -> None:
    """Receive Velodyne packets, assemble revolutions, and print one estimate per scan as a JSON line.

    Each line: sensor_time \\[s], speed_kmh \\[km/h], yaw_rate_degs \\[deg/s] (positive = left turn),
    speed_kmh_sigma, yaw_rate_degs_sigma (the model's own with a sigma head, else its validation RMS;
    sigma_source says which), quality and valid (drop lines with valid false), latency_ms (from the packet
    that completed the scan to the estimate), dt \\[s], points; with --filter also speed_kmh_filtered and
    yaw_rate_degs_filtered (the causal Kalman filter); with --smooth-lag K also smoothed_sensor_time,
    speed_kmh_smoothed and yaw_rate_degs_smoothed (the scan K lines back, smoothed with the K after it:
    later, and more accurate).
    Ctrl-C or SIGTERM stops it within 0.2 s and prints the counters of dropped, duplicate, reordered and lost packets.

    Example:

        lidarodom live paper.int8.onnx --port 2368 --out estimates.jsonl

        lidarodom live default --filter --smooth-lag 1 --out estimates.jsonl   # + causal and one-scan-late values

        lidarodom live run/best.pt --mcap drive.mcap --view   # then Foxglove: ws://127.0.0.1:8765
    """
    from lidarodom.live.session import LiveSession, check_live_options

    ros, out = options.pop("mcap_names"), options.pop("out")
    out = None if out is None or str(out) == cli.STDOUT else out  # the JSON lines are the data: stdout by default
    cli.set_output_mode(quiet=quiet, data_on_stdout=out is None)
    with cli.handle_errors(code=2):  # a value typer's ranges cannot express: a usage error
        checked = {k: options[k] for k in ("sensor", "backend", "duration_s", "cut_angle_deg")}
        options["sensor"] = check_live_options(**checked)
    cli.check_outputs(
        cli.OutputFile("--out", out, cli.Suffixes.JSON_LINES, "estimates.jsonl", stream=True),
        cli.OutputFile("--summary", options["summary"], cli.Suffixes.JSON, "summary.json"),
        cli.OutputFile("--mcap", options["mcap"], cli.Suffixes.MCAP, "drive.mcap"),
        force=options["force"],
    )
    mcap_opts, sigma = mcap_options(options["mcap"], ros), user_sigma(ros)
    config = build(LiveConfig, _FLAGS, model=model, out=out, mcap_options=mcap_opts, sigma=sigma, **options)
    with cli.handle_errors():
        result = LiveSession(config).run(report=_report)
    _report("info", f"stopped: {json.dumps(result.counters)}")
    if result.error:
        raise cli.fail(result.error)
    _exit_now_if_standalone()


def _report(level: str, line: str) -> None:
    """A line of the live session, on stderr (stdout carries the estimates)."""
    if level == "warning":
        cli.warn(line)
    elif level == "error":
        cli.err_console.print(f"[red]{escape(line)}[/]", highlight=False, soft_wrap=True)
    elif not cli.is_quiet():
        cli.err_console.print(line, highlight=False, markup=False)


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
