"""Shared fixtures: the real KITTI mini data set from ../shared (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from _shared import KITTI_MINI


@pytest.fixture(scope="session")
def kitti_mini() -> Path:
    if not (KITTI_MINI / "dataset" / "sequences").is_dir():
        pytest.skip(f"real KITTI mini data not found at {KITTI_MINI} (it lives in ../shared beside the repository)")
    return KITTI_MINI
