"""The one output-path check a command runs before it writes anything.

:func:`check_outputs` refuses two outputs on one path (the last written would silently replace the
others), a folder where a file goes, a suffix its format does not take, and an existing file (for an
MCAP output: its rosbag2 folder) unless ``force`` (a file lidarodom did not write must never be lost
to a repeated command).  A refusal is an :class:`OutputPathError` whose message names the flag.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from lidarodom.errors import LidarodomError

__all__ = ["MCAP_SUFFIXES", "OutputFile", "OutputPathError", "Suffixes", "check_new_file", "check_outputs"]

MCAP_SUFFIXES = (".mcap",)  # an output of these suffixes is written as a rosbag2 folder


class Suffixes:
    """The suffixes each output format takes (what :func:`check_outputs` compares a path's suffix with)."""

    FIGURE = (".png", ".pdf", ".svg")  # matplotlib picks the format from the suffix
    ONNX = (".onnx",)
    CHECKPOINT = (".pt",)
    CSV = (".csv",)
    MCAP = MCAP_SUFFIXES  # the one check_outputs knows as a rosbag2 folder
    JSON = (".json",)
    JSON_LINES = (".jsonl", ".ndjson", ".json")
    NPY = (".npy",)


class OutputPathError(LidarodomError, ValueError):
    """An output path refused before any work starts; the message names its flag and the path."""


@dataclass(frozen=True)
class OutputFile:
    """One file a command will write: its flag, its path (None: not asked for), the suffixes its format takes
    (empty: any), and a file name for the hint when the path is a folder."""

    flag: str
    path: Path | None
    suffixes: tuple[str, ...] = ()
    example: str = ""
    #: the command writes this output as a stream (opened, never renamed into place), so an existing
    #: device or pipe such as /dev/null takes it; an atomic writer's rename would replace the device
    stream: bool = False


def check_outputs(*outputs: OutputFile, force: bool, bag_folder: Callable[[Path], Path] | None = None) -> None:
    """Refuse the outputs that must not be written (see the module docstring); nothing when all are fine.

    ``bag_folder``: the rosbag2 folder an MCAP output (suffixes :data:`MCAP_SUFFIXES`) is written as;
    one already there is refused unless ``force`` (then the writer decides: it replaces a bag lidarodom
    wrote, never a user's folder).  None: no bag check.
    """
    seen: dict[Path, str] = {}
    for out in outputs:
        if out.path is None:
            continue
        path = Path(out.path)
        key = Path(os.path.abspath(path))
        if key in seen:
            raise OutputPathError(f"{seen[key]} and {out.flag} both name {path}: give each output its own file")
        seen[key] = out.flag
        if path.is_dir():
            hint = f", e.g. {out.flag} {path / out.example}" if out.example else ""
            raise OutputPathError(f"{out.flag} {path}: is a folder; give a file name{hint}")
        if path.exists() and not path.is_file():  # a device, a pipe or a socket
            if out.stream:
                continue
            raise OutputPathError(f"{out.flag} {path}: is not a regular file; give a file name (or - for stdout)")
        if path.exists() and not force:  # before the suffix: a user's file is what matters most
            raise OutputPathError(f"{out.flag} {path}: exists; pass --force to overwrite it, or choose another name")
        if out.suffixes == MCAP_SUFFIXES and not force and bag_folder is not None:
            _refuse_existing_bag(out.flag, path, bag_folder)
        if out.suffixes and path.suffix.lower() not in out.suffixes:
            wanted = " or ".join(out.suffixes)
            raise OutputPathError(
                f"{out.flag} {path}: this output is written as {wanted}; give a file name ending in {wanted}"
            )


def check_new_file(path, flag: str, *, force: bool, example: str = "", suffixes: tuple[str, ...] = ()) -> None:
    """:func:`check_outputs` for a single output."""
    check_outputs(OutputFile(flag, path, suffixes, example), force=force)


def _refuse_existing_bag(flag: str, path: Path, bag_folder: Callable[[Path], Path]) -> None:
    try:
        bag = bag_folder(path)
    except ValueError as exc:  # a path the bag layout refuses (e.g. a bare ".mcap"), named as its flag's
        raise OutputPathError(f"{flag} {exc}") from None
    if bag.exists():
        hint = "pass --force to replace a bag lidarodom wrote, or choose another name"
        raise OutputPathError(f"{flag} {path}: its rosbag2 folder {bag} exists; {hint}")
