"""What the bad-input battery shares: the Case row, the CLI runner and the small inputs it builds.

Each round-two module (``_battery_*.py``) holds a ``CASES`` dict of its own area; tests/test_bad_input.py
runs them all with the first battery's cases.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from typer.testing import CliRunner

from _synthetic import write_kitti_sequence
from _synthetic_store import make_synthetic_store
from lidarodom.cli import app
from lidarodom.image import ImageSpec
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

runner = CliRunner()


@dataclass
class Case:
    setup: Callable[[Path, list], list[str]]  # (tmp_path, cleanups) -> argv
    code: int
    words: tuple[str, ...]
    absent: tuple[str, ...] = ("Traceback", "np.float64", "weights_only=False")
    check: Callable[[Path, str], None] | None = None
    absent_extra: tuple[str, ...] = field(default=())


# ----------------------------------------------------------------------------- inputs
def kitti(tmp: Path, name: str = "00", **kw) -> Path:
    write_kitti_sequence(tmp / "k", name, **kw)
    return tmp / "k"


def store(tmp: Path) -> Path:
    return make_synthetic_store(tmp / "st", n_train=24, n_test=12)


SMALL_CORRNET = {"width": 8, "enc_width": 4, "max_shift": 3, "fc": 16, "sigma": True}


def checkpoint(path: Path, *, sensors=(), model: str = "odonet", kwargs: dict | None = None) -> Path:
    """A small untrained checkpoint (odonet, or ``model`` with ``kwargs``, e.g. SMALL_CORRNET)."""
    torch.manual_seed(0)
    kwargs = kwargs or {"width": 8, "fc": 32}
    ckpt = Checkpoint(
        model_name=model,
        model_kwargs=kwargs,
        spec=ImageSpec().model_dump(mode="json"),
        target_mean=[8.0, 0.0],
        target_std=[3.0, 0.2],
        model_state=create_model(model, **kwargs).state_dict(),
        sensors=list(sensors),
    )
    return save_checkpoint(ckpt, path)


def capture(path: Path) -> Path:
    """A VLP-16 capture of a few revolutions (as tests/sources/test_pcap.py writes it)."""
    from _synthetic import known_vlp16_scan
    from lidarodom.sim import pcap as sim_pcap

    ranges, az, t, _ = known_vlp16_scan(4 * 1824)
    payloads, first = sim_pcap.encode_vlp16_packets(ranges, np.full(ranges.shape, 100, np.uint8), az, t)
    writer = sim_pcap.Vlp16PcapWriter(path)
    writer.write_packets(payloads, first)
    writer.close()
    return path


def build(src: Path, out: Path, *extra: str) -> None:
    result = runner.invoke(app, ["build", str(src), "--out", str(out), "--workers", "1", *extra])
    assert result.exit_code == 0, result.output
