"""What a prediction run writes: the bag folder, the plot, the CSV last; a failure leaves none of them."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

import pytest

from lidarodom.inference.mcap_options import check_mcap_options, given_sigma, resolve_sigma
from lidarodom.inference.prediction_outputs import (
    OutputWriteError,
    check_bag_input,
    mcap_lines,
    write_prediction_outputs,
)


class FakeRun:
    """A PredictionRun's writers: a bag folder, a CSV that may fail."""

    def __init__(self, csv_error: Exception | None = None) -> None:
        self.csv_error, self.mcap_calls = csv_error, []

    def write_mcap(self, path: Path, **options):
        self.mcap_calls.append(options)
        bag = path.with_suffix("")
        bag.mkdir()
        (bag / path.name).write_bytes(b"mcap")
        return SimpleNamespace(bag=bag, written=3, copied=0, sigma_sources={"model"}, flagged=[])

    def write_csv(self, out) -> None:
        if self.csv_error is not None:
            raise self.csv_error
        out.write("sequence,frame\n")


def _draw(_run, path: Path) -> Path:
    path.write_bytes(b"png")
    return path


def test_the_bag_folder_and_the_plot_are_written_then_the_csv(tmp_path: Path) -> None:
    run, out = FakeRun(), io.StringIO()
    mcap, plot = tmp_path / "est.mcap", tmp_path / "p.png"
    writer = write_prediction_outputs(run, out, mcap=mcap, plot=plot, draw_plot=_draw, force=True)
    assert writer.bag == tmp_path / "est" and (tmp_path / "est" / "est.mcap").is_file() and plot.is_file()
    assert run.mcap_calls == [{"sigma": None, "input_bag": None, "force": True}] and out.getvalue()
    assert mcap_lines(writer, with_input=False) == [f"3 twist + odometry messages -> {writer.bag} (sigma: model)"]


def test_a_failure_removes_the_bag_folder_and_the_plot(tmp_path: Path) -> None:
    run = FakeRun(csv_error=OSError("disk full"))
    with pytest.raises(OSError, match="disk full"):
        write_prediction_outputs(
            run, io.StringIO(), mcap=tmp_path / "est.mcap", plot=tmp_path / "p.png", draw_plot=_draw
        )
    assert list(tmp_path.iterdir()) == []


def test_a_plot_that_cannot_be_drawn_is_named(tmp_path: Path) -> None:
    def broken(_run, _path):
        raise ValueError("no backend")

    with pytest.raises(OutputWriteError, match="could not draw the plot: no backend") as info:
        write_prediction_outputs(FakeRun(), io.StringIO(), plot=tmp_path / "p.png", draw_plot=broken)
    assert info.value.option == "plot"


def test_copying_an_input_bag_needs_a_bag_out_and_a_rosbag_in(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs --mcap"):
        check_bag_input(tmp_path, "rosbag", mcap=None)
    with pytest.raises(ValueError, match="is a kitti recording, not a ROS bag"):
        check_bag_input(tmp_path, "kitti", mcap=tmp_path / "e.mcap")
    check_bag_input(tmp_path, "rosbag", mcap=tmp_path / "e.mcap")


def test_the_mcap_options_and_the_sigma_are_checked_naming_the_flag() -> None:
    names = {"frame_id": "base_link", "odom_frame": "odom", "twist_topic": "/t", "odom_topic": "/o"}
    assert check_mcap_options(**names) == names
    with pytest.raises(ValueError, match="both '/t'"):
        check_mcap_options(**{**names, "odom_topic": "/t"})
    with pytest.raises(ValueError, match="go together"):
        given_sigma(1.0, None)
    assert given_sigma(None, None) is None and given_sigma(3.6, 1.0).source == "user"
    with pytest.raises(ValueError, match="no validation RMS"):
        resolve_sigma(None, None, None, required=True)
    assert resolve_sigma(None, None, None, required=False) is None
