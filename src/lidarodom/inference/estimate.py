"""One estimate of the motion between two scans, the field names every output uses, and small conversions.

The names (docs/conventions.md, "Field names") are ``quantity_unit[_modifier]``: ``speed_kmh``,
``yaw_rate_degs``, ``speed_kmh_sigma``, ``yaw_rate_degs_filtered``, ``speed_kmh_true`` ...  The
CSV of ``predict``, the live JSON lines, metrics.json and :class:`Estimate`'s report-unit
properties all spell them so; the attributes in SI (``speed``, ``speed_sigma``) carry no unit,
as everything inside the library is SI.  :data:`RENAMED_FIELDS` maps the names of earlier
releases onto these, for readers of files written before (:func:`upgrade_field_names`).
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass

import numpy as np

from lidarodom.units import to_degs, to_kmh

__all__ = [
    "FIELD_MODIFIERS",
    "QUANTITY_FIELDS",
    "RENAMED_FIELDS",
    "VALID_QUALITY",
    "Estimate",
    "field_name",
    "reported_quality",
    "upgrade_field_names",
]

#: The two estimated quantities in report units, as every output names them.
QUANTITY_FIELDS = ("speed_kmh", "yaw_rate_degs")
#: What may follow a quantity's name: its standard deviation, the causal filter's and the offline
#: smoother's value, the ground truth, an evaluation's prediction next to that truth; in a
#: report, a statistic of it (``rms``), and ``valid`` for one over the estimates flagged valid.
FIELD_MODIFIERS = ("sigma", "filtered", "smoothed", "true", "pred", "rms", "valid")
#: Names of earlier releases -> today's; read for one release, never written.
RENAMED_FIELDS = {
    "yaw_rate_dps": "yaw_rate_degs",
    "speed_sigma_kmh": "speed_kmh_sigma",
    "yaw_rate_sigma_degs": "yaw_rate_degs_sigma",
    "yaw_rate_dps_filtered": "yaw_rate_degs_filtered",
    "yaw_rate_dps_smoothed": "yaw_rate_degs_smoothed",
    "speed_rms_kmh": "speed_kmh_rms",
    "yaw_rate_rms_degs": "yaw_rate_degs_rms",
    "valid_speed_rms_kmh": "speed_kmh_rms_valid",
    "valid_yaw_rate_rms_degs": "yaw_rate_degs_rms_valid",
}


def field_name(quantity: str, *modifiers: str) -> str:
    """``speed_kmh`` / ``yaw_rate_degs`` followed by its modifiers: ``field_name("speed_kmh", "sigma")``."""
    if quantity not in QUANTITY_FIELDS:
        raise ValueError(f"unknown quantity {quantity!r}; known: {', '.join(QUANTITY_FIELDS)}")
    for modifier in modifiers:
        if modifier not in FIELD_MODIFIERS:
            raise ValueError(f"unknown field modifier {modifier!r}; known: {', '.join(FIELD_MODIFIERS)}")
    return "_".join((quantity, *modifiers))


def upgrade_field_names(names):
    """Today's name of each of ``names`` (a list of column names, or a dict's keys with its values kept).

    For a reader of a CSV, JSON line or metrics.json written by an earlier release; a name
    that was never renamed comes back as it is.  When a file holds both spellings, today's wins.
    """
    if isinstance(names, dict):
        out = {RENAMED_FIELDS.get(k, k): v for k, v in names.items() if k in RENAMED_FIELDS}
        out.update({k: v for k, v in names.items() if k not in RENAMED_FIELDS})
        return out
    return [RENAMED_FIELDS.get(n, n) for n in names]


#: an estimate is valid when its quality is at least this (docs/realtime.md, "Quality and the valid flag")
VALID_QUALITY = 0.5


@dataclass(frozen=True)
class Estimate:
    """The motion over the transition ending at ``stamp`` (SI units)."""

    speed: float  # m/s, mean over (t-1, t]
    yaw_rate: float  # rad/s, positive counter-clockwise (left turn)
    stamp: float  # s, the scan's timestamp (end of its sweep)
    latency_s: float  # data image + network, measured around update()
    dt: float  # s, time since the previous scan
    # A model's own standard deviation of this estimate (m/s, rad/s); None: the model has no sigma
    # head, and a writer takes the model's constant instead (Predictor.model_sigma).
    speed_sigma: float | None = None
    yaw_rate_sigma: float | None = None
    # How far the pair is one the network can be trusted on, in [0, 1] (the Predictor's measure,
    # docs/realtime.md "How quality is measured"); None: not known (an estimate built by hand).
    quality: float | None = None

    @property
    def valid(self) -> bool:
        """True unless a quality is known and below :data:`VALID_QUALITY` (a NaN quality is not valid)."""
        return self.quality is None or float(self.quality) >= VALID_QUALITY

    @property
    def speed_kmh(self) -> float:
        """The speed in km/h."""
        return to_kmh(self.speed)

    @property
    def yaw_rate_degs(self) -> float:
        """The yaw rate in deg/s (positive: a left turn)."""
        return float(to_degs(self.yaw_rate))

    @property
    def speed_kmh_sigma(self) -> float | None:
        """The model's own standard deviation of the speed in km/h; None without a sigma head."""
        return None if self.speed_sigma is None else float(to_kmh(self.speed_sigma))

    @property
    def yaw_rate_degs_sigma(self) -> float | None:
        """The model's own standard deviation of the yaw rate in deg/s; None without a sigma head."""
        return None if self.yaw_rate_sigma is None else float(to_degs(self.yaw_rate_sigma))

    @property
    def yaw_rate_dps(self) -> float:
        """Deprecated name of :attr:`yaw_rate_degs` (read for one release)."""
        warnings.warn("Estimate.yaw_rate_dps is renamed yaw_rate_degs", DeprecationWarning, stacklevel=2)
        return self.yaw_rate_degs


def reported_quality(estimate) -> float | None:
    """The quality an output writes for ``estimate``: a finite float, else None (unknown, or not finite)."""
    quality = getattr(estimate, "quality", None)
    return float(quality) if quality is not None and math.isfinite(float(quality)) else None


def is_tensor(value) -> bool:
    torch = sys.modules.get("torch")  # without torch imported, nothing is a tensor
    return torch is not None and isinstance(value, torch.Tensor)


def as_vector2(values) -> np.ndarray:
    if is_tensor(values):
        values = values.detach().cpu().numpy()
    return np.asarray(values, np.float64).reshape(2)
