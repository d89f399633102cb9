"""The options a recording's reader takes (``lidarodom build --gt ...``), as a pydantic model.

Each field is one reader option of :data:`lidarodom.sources.FORMATS`; its description, the command-line help,
starts with the formats that take it.  None: not given (the reader's own default).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sources.open_many import takers

__all__ = ["ReaderOptions"]


def _help(option: str, text: str) -> str:
    return f"{', '.join(takers(option))}: {text}"


class ReaderOptions(BaseModel):
    """The reader options; :func:`~lidarodom.sources.open_many.open_sources` refuses one no source takes."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    labels: str | None = Field(
        None, description=_help("labels", "auto (imu.csv if present, else poses) | imu | imu-true | poses.")
    )
    gt: Path | None = Field(None, description=_help("gt", "CSV of t, speed, yaw_rate (units in the header)."))
    scan_topic: str | None = Field(
        None, description=_help("scan_topic", "PointCloud2 or VelodyneScan topic (auto when unique).")
    )
    gt_topic: str | None = Field(
        None, description=_help("gt_topic", "Odometry or TwistStamped topic (auto when unique).")
    )
    yaw_topic: str | None = Field(None, description=_help("yaw_topic", "Imu topic for the yaw rate (optional)."))
    model: str | None = Field(None, description=_help("model", "sensor model, e.g. VLP16, HDL32E."))
    gt_time_offset_s: float | None = Field(
        None, description=_help("gt_time_offset_s", "seconds added to the --gt times (into the capture clock).")
    )
