"""The options of ``lidarodom build`` that :func:`~lidarodom.data.build.build_store` takes, and those of
``lidarodom merge`` (:func:`~lidarodom.data.merge.merge_stores`), as pydantic models.

Each field's description is its command-line help (the CLI generates its options from this model).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["BuildOptions", "MergeOptions"]


class BuildOptions(BaseModel):
    """How a store is built: the image spec and dtype, the workers, and what to do with what is there."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    spec: str = Field("paper", description="Image spec name (see `lidarodom image --help`).")
    image_dtype: str = Field("float16", description="Stored image dtype: float16 | float32 | uint8.")
    workers: int = Field(2, ge=1, le=2, description="Processes (or threads) computing images (at most 2).")
    executor: str = Field(
        "thread",
        description="thread (default: no start-up cost; the kernels release the GIL) | process (spawned pool).",
    )
    strict: bool = Field(False, description="Stop at the first unreadable scan instead of skipping it.")
    sensor: str | None = Field(
        None, description="The sensor that recorded the sources (vlp16, hdl64e, ...), where the format does not say."
    )
    force: bool = Field(
        False, description="Rebuild sequences already in the store; write into a folder that is not a store."
    )
    mix_sensors: bool = Field(False, description="Allow sequences of different sensors in one store.")


class MergeOptions(BaseModel):
    """Where ``lidarodom merge`` copies to, and which sequences (``mix_sensors`` is :class:`BuildOptions`')."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    out: Path = Field(..., description="The store to copy into (created, or appended to).")
    force: bool = Field(False, description="Write into a folder that is not a store.")
    sequences: str | None = Field(
        None, description="Copy only the sequences of these names, comma-separated (e.g. 00,03)."
    )
