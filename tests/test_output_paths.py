"""The output-path check of the library: each refusal an OutputPathError naming the flag, nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lidarodom.errors import LidarodomError
from lidarodom.output_paths import MCAP_SUFFIXES, OutputFile, OutputPathError, check_new_file, check_outputs


def _refusal(*outputs, force=False, bag_folder=None) -> str:
    with pytest.raises(OutputPathError) as info:
        check_outputs(*outputs, force=force, bag_folder=bag_folder)
    assert isinstance(info.value, LidarodomError) and isinstance(info.value, ValueError)
    return str(info.value)


def test_each_refusal_names_its_flag_and_path(tmp_path) -> None:
    csv = OutputFile("--out", tmp_path / "e.csv", (".csv",))
    check_outputs(csv, OutputFile("--plot", None, (".png",)), force=False)
    same = OutputFile("--mcap", tmp_path / "sub" / ".." / "e.csv", (".csv",))
    assert _refusal(csv, same) == f"--out and --mcap both name {same.path}: give each output its own file"
    (tmp_path / "d").mkdir()
    text = _refusal(OutputFile("--out", tmp_path / "d", (".csv",), "e.csv"))
    assert text == f"--out {tmp_path / 'd'}: is a folder; give a file name, e.g. --out {tmp_path / 'd' / 'e.csv'}"
    text = _refusal(OutputFile("--plot", tmp_path / "p.txt", (".png", ".svg")))
    assert text.endswith("this output is written as .png or .svg; give a file name ending in .png or .svg")
    (tmp_path / "e.csv").write_text("mine")
    assert _refusal(csv) == f"--out {tmp_path / 'e.csv'}: exists; pass --force to overwrite it, or choose another name"
    check_new_file(tmp_path / "e.csv", "--out", force=True, suffixes=(".csv",))
    assert (tmp_path / "e.csv").read_text() == "mine"


def test_an_mcap_output_refuses_its_existing_bag_folder(tmp_path) -> None:
    mcap = OutputFile("--mcap", tmp_path / "est.mcap", MCAP_SUFFIXES)

    def folder(path):  # the layout est.mcap -> est
        return path.with_suffix("")

    check_outputs(mcap, force=False, bag_folder=folder)
    (tmp_path / "est").mkdir()
    check_outputs(mcap, force=False)  # no bag layout given: no bag check
    text = _refusal(mcap, bag_folder=folder)
    hint = "pass --force to replace a bag lidarodom wrote, or choose another name"
    assert text == f"--mcap {mcap.path}: its rosbag2 folder {tmp_path / 'est'} exists; {hint}"
    check_outputs(mcap, force=True, bag_folder=folder)

    def refuses(path):
        raise ValueError(f"{path}: give the recording a name (e.g. estimates.mcap)")

    assert _refusal(OutputFile("--mcap", tmp_path / "x.mcap", MCAP_SUFFIXES), bag_folder=refuses).startswith("--mcap ")


def test_a_device_or_pipe_takes_only_a_streamed_output(tmp_path):
    """``live --out /dev/null`` streams into it; a file written by rename (predict's CSV) would replace
    the device itself, so that output refuses it, naming the flag."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for device in (Path(os.devnull), fifo):
        check_outputs(OutputFile("--out", device, (".jsonl",), stream=True), force=False)  # no suffix asked
        with pytest.raises(OutputPathError, match=r"--out .*: is not a regular file; give a file name \(or - for"):
            check_outputs(OutputFile("--out", device, (".csv",)), force=True)
