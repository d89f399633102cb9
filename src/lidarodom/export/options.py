"""The options of ``lidarodom export`` as a pydantic model (each description is its command-line help)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field

__all__ = ["ExportOptions"]


class ExportOptions(BaseModel):
    """Which graphs ``lidarodom export`` writes, and on which pairs it checks and calibrates them."""

    onnx: Path = Field(..., description="The fp32 ONNX graph to write (.onnx).")
    int8: Path | None = Field(None, description="Also write the int8-quantised graph (the fast path, .onnx).")
    calibration: Path | None = Field(
        None, description="A dataset store whose pairs calibrate int8 (default: synthetic street scans)."
    )
    n_calibration: int = Field(
        64, ge=1, description="Pairs that check both graphs against PyTorch and calibrate int8 (at least 1)."
    )
    force: bool = Field(False, description="Overwrite output files that exist.")
