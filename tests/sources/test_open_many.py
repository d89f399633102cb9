"""`open_sources`: several recordings, each opened with the reader options its format takes."""

from __future__ import annotations

from pathlib import Path

import pytest

from _synthetic import write_kitti_sequence
from lidarodom.sources import FORMATS, SourceError, open_sources
from lidarodom.sources.open_many import format_choices, takers


def test_the_format_choices_and_takers_come_from_the_registry() -> None:
    assert format_choices() == ("auto", *FORMATS)
    assert takers("gt") == ["pcap", "pcd"] and takers("scan_topic") == ["rosbag"] and takers("nothing") == []


def test_each_recording_is_opened_with_the_options_its_format_takes(tmp_path: Path) -> None:
    write_kitti_sequence(tmp_path / "a", "00", n=4)
    write_kitti_sequence(tmp_path / "b", "03", n=5)
    options = {"labels": "auto", "gt": None, "scan_topic": None}  # None and labels "auto": not given
    sequences = open_sources([tmp_path / "a", tmp_path / "b"], "auto", options, sensor="hdl64e")
    assert [s.name for s in sequences] == ["00", "03"] and {s.sensor for s in sequences} == {"hdl64e"}


def test_an_option_none_of_the_recordings_takes_is_refused_by_its_given_name(tmp_path: Path) -> None:
    write_kitti_sequence(tmp_path / "k", "00", n=4)
    with pytest.raises(
        SourceError, match=r"^--scan-topic /points: does not apply to .* \(format kitti\); it is for rosbag"
    ):
        open_sources([tmp_path / "k"], options={"scan_topic": "/points"}, names={"scan_topic": "--scan-topic"})
    with pytest.raises(SourceError, match=r"^format must be one of auto, kitti"):
        open_sources([tmp_path / "k"], "laz")
    with pytest.raises(SourceError, match=r"^--sensor: "):
        open_sources([tmp_path / "k"], sensor="no-such-lidar", names={"sensor": "--sensor"})
