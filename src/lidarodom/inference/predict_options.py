"""The options of ``lidarodom predict`` and the part of a recording a command reads, as pydantic models.

Each field's description is its command-line help (the CLI generates its options from these models).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from lidarodom.inference.refine import REFINE_HELP

__all__ = ["PredictOptions", "RecordingPart"]


class RecordingPart(BaseModel):
    """The part of a recording to read (``--sequence``, ``--n-scans``, ``--jump``, as kiss-icp's pipeline)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sequence: str | None = Field(
        None,
        description="Only this sequence of the recording: its name (e.g. 07) or its index (0 = the first). "
        "Default: all.",
    )
    n_scans: int | None = Field(
        None,
        ge=1,
        description="Only the first N scans of each sequence after --jump (N scans give N-1 estimates). Default: all.",
    )
    jump: int = Field(0, ge=0, description="Skip the first J scans of each sequence.")


class PredictOptions(BaseModel):
    """What ``lidarodom predict`` writes, with which model, from which recording format."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    out: Path = Field(Path("estimates.csv"), description="CSV: sequence,frame,t,speed_kmh,... ('-': to stdout).")
    model: str = Field("default", description="'default' (bundled), a checkpoint .pt or an .onnx.")
    format: str = Field("auto", description="Format of the recording (see `lidarodom build --help`).")
    plot: Path | None = Field(None, description="Also draw speed and yaw rate over time (PNG, PDF or SVG).")
    mirror: bool = Field(False, description="Test-time mirror averaging: each estimate with that of the mirrored pair.")
    filtered: bool = Field(
        False, description="Add speed_kmh_filtered, yaw_rate_degs_filtered: through the causal filter."
    )
    smoothed: bool = Field(
        False,
        description="Add speed_kmh_smoothed, yaw_rate_degs_smoothed: through the offline smoother (uses later scans).",
    )
    row_check: bool = Field(True, description="Refuse a sensor whose elevation band misses the model's rows.")
    refine: bool = Field(True, description=REFINE_HELP)
    any_sensor: bool = Field(
        False, description="Run anyway when a single-sensor model meets another sensor's scans (recorded)."
    )
    scan_topic: str | None = Field(
        None, description="ROS bag: the PointCloud2 or VelodyneScan topic (auto when unique)."
    )
    mcap: Path | None = Field(
        None,
        description="Also write ROS 2 TwistWithCovarianceStamped + Odometry messages as a rosbag2: "
        "--mcap estimates.mcap writes the folder estimates/ (estimates.mcap and metadata.yaml in it).",
    )
    mcap_with_input: bool = Field(
        False, description="ROS bag input: the bag written holds the input bag's messages too."
    )
    force: bool = Field(False, description="Overwrite output files that exist.")
