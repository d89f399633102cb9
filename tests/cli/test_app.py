"""The command line's conventions, each defined once in lidarodom.cli.common: errors, streams, quiet, data outputs."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import pytest
import typer
from rich.console import Console
from typer.testing import CliRunner

from _synthetic_store import make_synthetic_store
from lidarodom.cli import app
from lidarodom.cli import app as app_module
from lidarodom.cli import common as cli
from lidarodom.cli.common import console, handle_errors, open_data_output, progress_bar, set_output_mode
from lidarodom.errors import LidarodomError

runner = CliRunner()


@pytest.fixture(autouse=True)
def _normal_mode():
    set_output_mode(quiet=False, data_on_stdout=False)
    yield
    set_output_mode(quiet=False, data_on_stdout=False)


def _library_errors() -> dict[type, type]:
    """Every library exception class -> the built-in base it has always had."""
    from lidarodom.adapt.config import AdaptError
    from lidarodom.data.dataset import SpecMismatchError
    from lidarodom.data.store import StoreError
    from lidarodom.evaluation.run import EvaluateError
    from lidarodom.evaluation.sigma_refit import RecalibrateError
    from lidarodom.export.checkpoint_export import ExportMismatch
    from lidarodom.export.int8_inputs import CalibrationError
    from lidarodom.inference.finite import NonFiniteEstimateError
    from lidarodom.inference.recording import ElevationBandError
    from lidarodom.live.session import LiveError
    from lidarodom.models import ModelError
    from lidarodom.models.checkpoint import CheckpointError
    from lidarodom.sensors import SensorMismatchError
    from lidarodom.sim.disk import DiskSpaceError
    from lidarodom.sources.base import SourceError
    from lidarodom.sources.libpcap import PcapError
    from lidarodom.training.run_folder import TrainError
    from lidarodom.training.split import DataSplitError

    bases = {cls: ValueError for cls in (AdaptError, SpecMismatchError, StoreError, RecalibrateError)}
    bases |= {cls: ValueError for cls in (EvaluateError, CalibrationError, ExportMismatch, NonFiniteEstimateError)}
    bases |= {cls: ValueError for cls in (ElevationBandError, LiveError, ModelError, CheckpointError, SourceError)}
    bases |= {SensorMismatchError: ValueError, PcapError: ValueError, DataSplitError: ValueError}
    return bases | {TrainError: RuntimeError, DiskSpaceError: OSError}


def test_every_library_error_is_a_lidarodom_error_and_keeps_its_old_base() -> None:
    for cls, base in _library_errors().items():
        assert issubclass(cls, LidarodomError) and issubclass(cls, base), cls


def _exit_of(error: BaseException, **kw) -> tuple[int, str]:
    buffer = io.StringIO()
    cli.err_console.file = buffer
    try:
        with pytest.raises(typer.Exit) as caught, handle_errors(**kw):
            raise error
    finally:
        cli.err_console.file = None  # back to sys.stderr, resolved at each print
    return caught.value.exit_code, " ".join(buffer.getvalue().split())


def test_the_error_mapper_gives_the_message_and_exit_code_1() -> None:
    from lidarodom.data.store import StoreError

    assert _exit_of(StoreError("st: not a lidarodom store")) == (1, "error: st: not a lidarodom store")
    assert _exit_of(ValueError("bad [onnx] value"), flag="--spec:") == (1, "error: --spec: bad [onnx] value")
    assert _exit_of(ImportError("pip install 'lidarodom[onnx]'"), code=2) == (2, "error: pip install 'lidarodom[onnx]'")


def test_the_error_mapper_names_the_path_of_an_os_error() -> None:
    code, text = _exit_of(PermissionError(13, "Permission denied", "/data/out.csv"))
    assert code == 1 and "/data/out.csv" in text and "Permission denied" in text
    assert _exit_of(OSError("disk full"))[1] == "error: disk full"  # no path known: the message as it is


def test_the_error_mapper_lets_bugs_and_exits_through() -> None:
    with pytest.raises(KeyError), handle_errors():
        raise KeyError("a bug keeps its traceback")
    with pytest.raises(typer.Exit) as caught, handle_errors():
        raise typer.Exit(3)
    assert caught.value.exit_code == 3


def _printed(*, quiet: bool, data_on_stdout: bool) -> tuple[str, str]:
    out, err = io.StringIO(), io.StringIO()
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = out, err
    try:
        set_output_mode(quiet=quiet, data_on_stdout=data_on_stdout)
        console.print("summary")
    finally:
        sys.stdout, sys.stderr = saved
    return out.getvalue(), err.getvalue()


def test_summaries_move_to_stderr_when_data_is_on_stdout_and_vanish_when_quiet() -> None:
    assert _printed(quiet=False, data_on_stdout=False) == ("summary\n", "")
    assert _printed(quiet=False, data_on_stdout=True) == ("", "summary\n")
    assert _printed(quiet=True, data_on_stdout=False) == ("", "")


def test_each_invocation_starts_in_the_normal_mode(tmp_path: Path) -> None:
    store = make_synthetic_store(tmp_path / "st", n_train=6, n_test=4)
    set_output_mode(quiet=True, data_on_stdout=True)  # left over from an earlier command in this process
    result = runner.invoke(app, ["info", str(store)], terminal_width=200)
    assert result.exit_code == 0 and "total" in result.stdout
    quiet = runner.invoke(app, ["info", str(store), "-q"], terminal_width=200)
    assert quiet.exit_code == 0 and quiet.output == ""
    as_json = runner.invoke(app, ["info", str(store), "--json", "--quiet"])
    assert json.loads(as_json.stdout)["frames"] == 10  # the data still goes out


def test_errors_reach_stderr_when_quiet(tmp_path: Path) -> None:
    result = runner.invoke(app, ["info", str(tmp_path / "nothing"), "--quiet"], terminal_width=400)
    assert result.exit_code == 1 and result.stdout == ""
    assert "not a lidarodom store" in result.stderr


def test_a_data_output_of_dash_is_stdout_and_anything_else_a_path() -> None:
    assert open_data_output("-") is sys.stdout
    assert open_data_output("-.csv") == Path("-.csv")
    assert open_data_output(Path("out") / "est.csv") == Path("out/est.csv")


def test_the_progress_bar_is_on_stderr_and_off_when_quiet() -> None:
    bar = progress_bar("frames", 10)
    assert bar.console.stderr and not bar.live.console.quiet and bar.tasks[0].total == 10
    assert bar.tasks[0].description == "frames"
    set_output_mode(quiet=True, data_on_stdout=False)
    assert progress_bar("frames").disable


def test_units_in_brackets_survive_the_help_and_the_summary_headers() -> None:
    from lidarodom.cli.common import summary_table
    from lidarodom.demo import comparison_table
    from lidarodom.training.progress_view import run_table

    text = " ".join(runner.invoke(app, ["live", "--help"], env={"COLUMNS": "220"}).output.split())
    assert "sensor_time [s], speed_kmh [km/h], yaw_rate_degs [deg/s]" in text
    row = {"epoch": 1, "val_rms_speed_kmh": 1.0, "val_rms_yaw_degs": 2.0}
    train = type("Run", (), {"run_dir": "run", "stopped": "done", "best": row, "last": row})()
    metric = {"speed_kmh": {"rms": 1.0}, "yaw_rate_degs": {"rms": 1.0}}
    demo = type("Demo", (), {"test": metric, "by_area": {}, "filtered": None, "smoothed": None})()
    demo.train_rms = {"speed_kmh": 1.0, "yaw_rate_degs": 1.0}
    for table in (summary_table(**run_table(train)), summary_table(**comparison_table(demo))):
        rendered = io.StringIO()
        Console(file=rendered, width=200).print(table)
        assert "[km/h]" in rendered.getvalue() and "[deg/s]" in rendered.getvalue()


def test_the_force_and_quiet_options_are_defined_once() -> None:
    assert app_module is not None
    assert cli.FORCE_OPTION.param_decls == ("--force",) and cli.QUIET_OPTION.param_decls == ("--quiet", "-q")


def test_progress_columns_are_named_or_text_templates() -> None:
    from rich.progress import BarColumn, TextColumn, TimeRemainingColumn

    bar = progress_bar("x", 3, columns=("bar", "left", "{task.fields[info]}"), info="")
    kinds = [type(c) for c in bar.columns]
    assert kinds == [BarColumn, TimeRemainingColumn, TextColumn] and bar.columns[2].text_format == "{task.fields[info]}"


def test_stop_signal_is_true_after_sigterm_or_sigint_or_the_duration() -> None:
    import os
    import signal
    import time

    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        for sig in (signal.SIGTERM, signal.SIGINT):
            should_stop = cli.stop_signal()
            assert not should_stop()
            os.kill(os.getpid(), sig)
            time.sleep(0.01)  # the handler runs in the main thread, between bytecodes
            assert should_stop()
        should_stop = cli.stop_signal(0.05)
        assert not should_stop()
        time.sleep(0.1)
        assert should_stop()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def test_the_error_mapper_prefixes_an_os_error_with_its_flag() -> None:
    error = FileNotFoundError(2, "No such file or directory", "/nowhere/x.csv")
    text = "[Errno 2] No such file or directory: '/nowhere/x.csv'"  # the path once: the message has it
    assert _exit_of(error, flag="--out") == (1, f"error: --out {text}")
    assert _exit_of(error, flags={FileNotFoundError: "--model"}) == (1, f"error: --model {text}")
