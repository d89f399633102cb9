"""The options of ``lidarodom evaluate`` as a pydantic model (each description is its command-line help)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field

from lidarodom.inference.refine import REFINE_HELP

__all__ = ["EvaluateOptions"]


class EvaluateOptions(BaseModel):
    """Where ``lidarodom evaluate`` writes its report, against which baselines, on which sequences."""

    out: Path = Field(Path("report"), description="Report folder to write.")
    baseline: str = Field(
        "constant,zero", description="Comma-separated: kiss-icp, kiss-icp-fov, constant, zero ('' for none)."
    )
    role: str | None = Field(
        None, description="Only sequences with this role (default: 'test' when the store has any, else all)."
    )
    force: bool = Field(False, description="Write the report into --out even if it is not a report folder.")
    filtered: bool = Field(
        True, description="Also report the estimates through the causal filter and the offline smoother (sigma head)."
    )
    row_check: bool = Field(
        True, description="Refuse data whose sensor leaves rows of the model's image empty over the first 50 scans."
    )
    refine: bool = Field(True, description=REFINE_HELP)
