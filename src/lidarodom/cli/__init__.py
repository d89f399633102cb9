"""Command-line interface: thin wrappers that parse, call one library function, summarise.

Each command lives in its own module and registers itself on :data:`app`.
"""

from __future__ import annotations

import importlib

from lidarodom.cli.app import app

# Importing a command module registers its command; this order is the --help order:
# the whole job first, then the pipeline's steps, then the real-time tools.
COMMAND_MODULES = (
    "demo_cmd",
    "simulate_cmd",
    "build_cmd",
    "merge_cmd",
    "info_cmd",
    "train_cmd",
    "evaluate_cmd",
    "calibrate_cmd",
    "refit_head_cmd",
    "adapt_cmd",
    "predict_cmd",
    "image_cmd",
    "export_cmd",
    "live_cmd",
    "replay_cmd",
    "ros2_cmd",
)
for _name in COMMAND_MODULES:
    importlib.import_module(f"lidarodom.cli.{_name}")


def main() -> None:
    app()


__all__ = ["app", "main"]
