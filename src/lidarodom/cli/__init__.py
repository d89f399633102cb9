"""Command-line interface: thin wrappers that parse, call one library function, summarise.

Each command lives in its own module and registers itself on :data:`app`.
"""

from __future__ import annotations

import importlib

from lidarodom.cli.common import app

# Importing a command module registers its command; this order is the --help order:
# the whole job first, then the pipeline's steps, then the real-time tools.
COMMAND_MODULES = ("demo", "simulate", "build", "merge", "info", "train", "evaluate", "calibrate", "refit_head")
COMMAND_MODULES += ("adapt", "predict", "image", "export", "live", "replay", "ros2")  # each NAME of cli/NAME_cmd.py
for _name in COMMAND_MODULES:
    importlib.import_module(f"lidarodom.cli.{_name}_cmd")

main = app  # the console script's entry point (pyproject.toml), and python -m lidarodom's
__all__ = ["app", "main"]
