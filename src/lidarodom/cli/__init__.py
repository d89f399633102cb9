"""Command-line interface: thin wrappers that parse, call one library function, summarise.

Each command lives in its own module and registers itself on :data:`app`.
"""

from __future__ import annotations

from lidarodom.cli.app import app

# Importing the command modules registers their commands (order = --help order):
# the whole job first, then the pipeline's steps, then the real-time tools.
from lidarodom.cli import demo_cmd  # noqa: E402,F401
from lidarodom.cli import simulate_cmd  # noqa: E402,F401
from lidarodom.cli import build_cmd  # noqa: E402,F401
from lidarodom.cli import info_cmd  # noqa: E402,F401
from lidarodom.cli import train_cmd  # noqa: E402,F401
from lidarodom.cli import evaluate_cmd  # noqa: E402,F401
from lidarodom.cli import image_cmd  # noqa: E402,F401
from lidarodom.cli import export_cmd  # noqa: E402,F401
from lidarodom.cli import live_cmd  # noqa: E402,F401
from lidarodom.cli import replay_cmd  # noqa: E402,F401

def main() -> None:
    app()


__all__ = ["app", "main"]
