"""The options of ``lidarodom image`` as a pydantic model (each description is its command-line help)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field

__all__ = ["ImageOptions"]


class ImageOptions(BaseModel):
    """Which data image ``lidarodom image`` renders, and where it writes it."""

    out: Path = Field(Path("image.png"), description="PNG (or PDF/SVG) to write.")
    spec: str = Field("paper", description="Image spec: paper, vlp16_rows, full360, half_degree.")
    previous: Path | None = Field(None, description="The scan at t-1, drawn below (the network's second channel).")
    npy: Path | None = Field(None, description="Also save the image array (float32) as .npy.")
    force: bool = Field(False, description="Overwrite output files that exist.")
