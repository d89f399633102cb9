"""Finite estimates or a refusal: the guard on every output of a :class:`~lidarodom.inference.predictor.Predictor`.

A network whose weights hold NaN or infinite values (a training that diverged, a few
kilobytes of a checkpoint overwritten) computes NaN or ±inf, and the clamp of speed to
>= 0 turns -inf into a plausible-looking 0.  Such a number must never reach a CSV, a JSON
line or an MCAP: the predictor runs a probe pair when a model is loaded (a broken model is
refused before any work starts) and checks every batch after that (weights that are finite
can still overflow on some input).  :class:`NonFiniteEstimateError` is a ValueError, which
every command that loads a model already reports as a clean error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec, make_image

if TYPE_CHECKING:
    from lidarodom.data.dataset import PairDataset

__all__ = ["NonFiniteEstimateError", "check_finite", "pair_name", "probe_pair"]

PROBE_WHERE = "the test pair every model is run on when it is loaded (a synthetic street scan)"


class NonFiniteEstimateError(LidarodomError, ValueError):
    """The model's estimate of one pair is NaN or infinite: its weights are broken."""

    def __init__(self, source: str, where: str, speed: float, yaw_rate: float) -> None:
        self.source, self.where, self.values = source, where, (float(speed), float(yaw_rate))
        super().__init__(
            f"{source}: the model's estimate is not finite (speed {speed:g} m/s, yaw rate {yaw_rate:g} rad/s) "
            f"on {where}: its weights hold NaN or infinite values, or overflow (a training that diverged, or "
            "a damaged file); no estimate of such a model is written. Retrain, or use another checkpoint"
        )

    def at(self, where: str) -> NonFiniteEstimateError:
        """The same error on a better-named pair (the caller knows the sequence and frame)."""
        return NonFiniteEstimateError(self.source, where, *self.values)


def check_finite(estimates: np.ndarray, *, source: str, where: Callable[[int], str]) -> None:
    """Raise :class:`NonFiniteEstimateError` for the first row of ``estimates`` (B, 2) that is not finite.

    ``where(k)`` names row ``k`` (only called on a failure).
    """
    bad = np.flatnonzero(~np.isfinite(estimates).all(axis=1))
    if bad.size:
        k = int(bad[0])
        raise NonFiniteEstimateError(source, where(k), *estimates[k, :2])


def probe_pair(spec: ImageSpec) -> np.ndarray:
    """(1, 2, H, W) float32: a ring of points 10 m around the sensor, twice (also the warm-up's input)."""
    ring = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    points = np.stack([10.0 * np.cos(ring), 10.0 * np.sin(ring), np.full_like(ring, -0.2)], axis=1)
    image = make_image(points.astype(np.float32), spec=spec)
    return np.stack([image, image])[None]


def pair_name(dataset: PairDataset, i: int) -> str:
    """Sample ``i`` of ``dataset`` as its sequence and frame (its mirror image past the un-mirrored pairs)."""
    info, k = dataset.pair_info(), i % dataset.n_pairs
    mirrored = "the mirror image of " if i >= dataset.n_pairs else ""
    return f"{mirrored}sequence {info['sequence'][k]}, frame {int(info['frame_to'][k])}"
