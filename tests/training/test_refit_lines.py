"""What ``lidarodom refit-head`` shows of a refit, as plain lines: a known answer."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from lidarodom.training.head_refit import summary_lines


def test_the_refit_and_the_next_step() -> None:
    refit = SimpleNamespace(pairs=1200, stores=["a", "b"], epochs=3, first_epoch_loss=0.5, last_epoch_loss=0.25)
    assert summary_lines(refit, Path("x.pt")) == [
        "head refitted on 1,200 pairs of 2 store(s), 3 epochs: loss 0.5000 -> 0.2500",
        "written: x.pt; next: lidarodom calibrate x.pt HELD_OUT --out calibrated.pt",
    ]
