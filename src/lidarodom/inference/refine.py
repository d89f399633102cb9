"""Coarse to fine: motion beyond the network's reach, read as residuals of a warped pair.

The network reads motion per scan well up to about 1.5 m (BENCHMARKS.md, "The speed
envelope"); beyond that it flattens, so a car at 100 km/h and 10 Hz (2.8 m a scan) reads
low.  Given scan t-1 warped to where scan t would see it after a hypothesised planar move
``h``, the network reads what is left, ``D - h``, and it reads a left-over of 0.4-1 m best:
near zero a warped scan reads slightly forward (its holes look like motion), and it cannot
read a negative one.  So an estimate ``E`` beyond ``start_m`` a scan is refined:

    repeat: for each lead c in (lead_near_m, lead_far_m):
                E_c = (E - c) + network(image t, image of scan t-1 warped by E - c)
            if they agree (|E_near - E_far| < agree_m): E = their mean; a network that reads
                the scene's motion gives one answer from both leads
            elif E_near > E_far: E = E_near, a climb: the far lead is beyond reach, or the
                network reads a prior whatever the warp (open roads: answers a lead apart)
            else: refused
    until an agreed step moves E less than converged_m (accepted), or max_steps (refused).

Only pairs whose plain image shows lateral structure (``min_matched`` pixels matched by the
witness) are refined: where it shows none, the network's reading is a prior, warped or not.
An accepted refinement replaces the estimate; its sigma is the network's on the warped pairs,
widened by the witness (:mod:`lidarodom.inference.quality`) on the near pair and by half the
two readings' spread.  A refused one keeps the plain estimate, which is then not valid (quality
capped at ``REFUSED_QUALITY``) and its sigma grows by the spread.  This is the cost volume over
motion hypotheses of issue 28 with the network as the score; it needs no retraining.  The warp
is planar and rigid (no deskew) and needs the raw points of scan t-1, so it runs where scans
are read: ``Predictor.update`` (``predict``, ``live``, ``ros2``) and ``evaluate`` of a recording.
Its settings were chosen on the envelope preset's seed-0 drives (docs/realtime.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from lidarodom.geometry import warp_planar
from lidarodom.image import ImageSpec, make_image
from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.quality import honest_sigma, image_flow, pair_quality

if TYPE_CHECKING:
    from lidarodom.inference.predictor import Predictor

__all__ = [
    "REFINE_HELP",
    "REFUSED_QUALITY",
    "RefineConfig",
    "Refinement",
    "refine_estimates",
    "refine_motion",
    "warped_image",
]

# Network pairs (B, 2, H, W) -> (motion per scan (B, 2) in m and rad, sigma per scan (B, 2)), unclamped
PerScanNetwork = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray | None]]


REFINE_HELP = (
    "Refine estimates on the raw scans: beyond the network's reach (1.5 m a scan) on warped pairs, "
    "then by registering each pair (docs/realtime.md)."
)
REFUSED_QUALITY = 0.25  # under the valid threshold (0.5): a reading that warps disagree on is not valid


class RefineConfig(BaseModel):
    """When and how an estimate is refined on warped pairs (chosen on simulated validation drives)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="refine estimates beyond start_m a scan on warped pairs")
    start_m: float = Field(1.5, gt=0, description="motion per scan [m] of the plain estimate from which to refine")
    start_invalid_m: float | None = Field(
        None, gt=0, description="an estimate flagged not valid is refined from this motion per scan [m] (None: off)"
    )
    lead_near_m: float = Field(0.4, ge=0, description="the nearer left-over [m] each warp leaves the network")
    lead_far_m: float = Field(1.0, gt=0, description="the farther left-over [m]")
    agree_m: float = Field(0.3, gt=0, description="the two readings must agree within this [m per scan]")
    converged_m: float = Field(0.1, gt=0, description="a step that moves the estimate less has converged")
    max_steps: int = Field(6, ge=1, le=16, description="refinement steps at most (two network passes each)")
    sigma_factor: float = Field(
        1.35, gt=0, description="on a refined estimate's sigma: warped pairs read tighter than they are"
    )
    min_matched: int = Field(
        130, ge=0, description="pixels the witness must match in the plain pair: the scene shows lateral structure"
    )

    @property
    def lowest_start_m(self) -> float:
        """The least motion per scan [m] from which any estimate is refined (flagged or not)."""
        return self.start_m if self.start_invalid_m is None else min(self.start_m, self.start_invalid_m)

    @model_validator(mode="after")
    def _far_beyond_near(self) -> RefineConfig:
        if self.lead_far_m <= self.lead_near_m:  # a climb reads the near lead as the one within reach
            raise ValueError(f"lead_far_m ({self.lead_far_m}) must exceed lead_near_m ({self.lead_near_m})")
        return self


@dataclass(frozen=True)
class Refinement:
    """Refined motion per scan of a batch of pairs, and how it went."""

    motion: np.ndarray  # (B, 2) m and rad per scan: where the last step left it
    sigma: np.ndarray | None  # (B, 2) the network's sigma per scan on the last step's pairs (NaN: none)
    spread: np.ndarray  # (B, 2) |near - far| reading of the last step
    steps: np.ndarray  # (B,) steps run
    accepted: np.ndarray  # (B,) the last step agreed and moved less than converged_m
    near_pairs: np.ndarray  # (B, 2, H, W) the near pair of the last step taken (for the witness)
    near_hypothesis: np.ndarray  # (B, 2) the warp of those pairs: the witness reads motion - this


def warped_image(points: np.ndarray, motion: np.ndarray, *, spec: ImageSpec) -> np.ndarray:
    """The data image of scan t-1's ``points`` (N, >=3) seen after ``motion`` (m, rad per scan)."""
    moved = warp_planar(points, distance=float(motion[0]), yaw=float(motion[1]))
    return make_image(moved.astype(np.float32), spec=spec)


def _read_at(network: PerScanNetwork, images_t, previous_points, hypotheses, spec):
    """The network's motion per scan of each pair with scan t-1 warped by its hypothesis."""
    warped = np.stack([warped_image(p, h, spec=spec) for p, h in zip(previous_points, hypotheses)])
    pairs = np.stack([images_t, warped], axis=1)
    reading, sigma = network(pairs)
    return hypotheses + reading, sigma, pairs


def refine_motion(
    network: PerScanNetwork,
    images_t: np.ndarray,
    previous_points: list[np.ndarray],
    start: np.ndarray,
    *,
    spec: ImageSpec,
    config: RefineConfig,
) -> Refinement:
    """Refine motions per scan ``start`` (B, 2) of the pairs whose scan t is ``images_t`` (B, H, W).

    ``previous_points[b]``: the raw points of pair b's scan t-1; ``network``: pairs -> motion and
    sigma per scan, unclamped (:meth:`Predictor.network_per_scan`).  Every row is refined.
    """
    b = len(images_t)
    if len(previous_points) != b or np.shape(start) != (b, 2):
        raise ValueError(f"{b} scans need {b} previous scans and (B, 2) starting motions, got {np.shape(start)}")
    motion = np.array(start, np.float64)
    sigma, spread = np.full((b, 2), np.nan), np.zeros((b, 2))
    steps, accepted = np.zeros(b, np.int64), np.zeros(b, bool)
    near_pairs = np.zeros((b, 2, *spec.shape), np.float32)
    near_hypothesis, active = np.full((b, 2), np.nan), np.ones(b, bool)
    for _ in range(config.max_steps):
        rows = np.flatnonzero(active)
        if len(rows) == 0:
            break
        readings = []
        for lead in (config.lead_near_m, config.lead_far_m):
            h = motion[rows].copy()
            h[:, 0] = np.maximum(h[:, 0] - lead, 0.0)
            readings.append((h, *_read_at(network, images_t[rows], [previous_points[i] for i in rows], h, spec)))
        (h_near, near, s_near, pairs_near), (_, far, s_far, _) = readings
        spread[rows] = np.abs(near - far)
        agree = spread[rows, 0] < config.agree_m
        # the far lead read less: it is beyond the network's reach (or the scene shows no motion at all):
        # step up on the near reading, and let a later step's agreement tell the two apart
        climb = ~agree & (near[:, 0] > far[:, 0])
        new = np.where(agree[:, None], 0.5 * (near + far), near)
        settled = agree & (np.abs(new[:, 0] - motion[rows, 0]) < config.converged_m)
        go = agree | climb
        taken = rows[go]
        motion[taken] = new[go]
        motion[taken, 0] = np.maximum(motion[taken, 0], 0.0)
        near_pairs[taken], near_hypothesis[taken] = pairs_near[go], h_near[go]
        if s_near is not None and s_far is not None:
            sigma[taken] = np.where(agree[:, None], 0.5 * (s_near + s_far), s_near)[go]
        steps[rows] += 1
        accepted[rows] = settled
        active[rows[settled | ~go]] = False
    has_sigma = bool(np.isfinite(sigma).any()) or b == 0
    return Refinement(motion, sigma if has_sigma else None, spread, steps, accepted, near_pairs, near_hypothesis)


def refine_estimates(
    predictor: Predictor,
    pairs: np.ndarray,
    previous_points: list[np.ndarray | None],
    plain: tuple[np.ndarray, np.ndarray | None, np.ndarray],
    period,
    config: RefineConfig | None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
    """The predictor's SI ``plain`` (estimates, sigmas or None, qualities) of ``pairs`` (B, 2, H, W),
    refined where beyond ``config.start_m`` a scan and scan t-1's points are given (None: off).

    Returns (estimates, sigmas, qualities, steps (B,), accepted (B,)): SI, as
    :meth:`Predictor.predict_batch` gives them; ``steps`` 0 where not refined.
    """
    estimate, sigma, quality = (None if a is None else np.array(a, np.float64) for a in plain)
    p = np.broadcast_to(np.asarray(period, np.float64).reshape(-1), (len(pairs),))
    steps, taken = np.zeros(len(pairs), np.int64), np.zeros(len(pairs), bool)
    has_points = np.array([q is not None for q in previous_points], bool)
    pairs = np.asarray(pairs, np.float32)
    rows = refinable_rows(pairs, estimate * p[:, None], has_points, spec=predictor.spec, config=config, quality=quality)
    if len(rows) == 0:
        return estimate, sigma, quality, steps, taken
    found = refine_motion(
        predictor.network_per_scan,
        pairs[rows, 0],
        [previous_points[i] for i in rows],
        estimate[rows] * p[rows, None],
        spec=predictor.spec,
        config=config,
    )
    ok, pr = found.accepted, p[rows][:, None]
    accepted, refused = rows[ok], rows[~ok]
    steps[rows], taken[accepted] = found.steps, True
    estimate[accepted] = found.motion[ok] / pr[ok]
    if ok.any():
        _accepted_sigma_and_quality(predictor, found, ok, pr[ok], sigma, quality, accepted, config)
    quality[refused] = np.minimum(quality[refused], REFUSED_QUALITY)
    if sigma is not None:
        sigma[refused] = np.sqrt(sigma[refused] ** 2 + (found.spread[~ok] / pr[~ok]) ** 2)
    return estimate, sigma, quality, steps, taken


def refinable_rows(
    pairs: np.ndarray,
    per_scan: np.ndarray,
    has_points: np.ndarray,
    *,
    spec: ImageSpec,
    config: RefineConfig | None,
    quality: np.ndarray | None = None,
) -> np.ndarray:
    """Indices of the pairs (B, 2, H, W) to refine: motion per scan (B, 2) beyond ``start_m``, scan
    t-1's points at hand (``has_points``, (B,)), and lateral structure in the plain pair (``min_matched``)."""
    if config is None or not config.enabled:
        return np.zeros(0, np.int64)
    beyond = per_scan[:, 0] > config.start_m
    if config.start_invalid_m is not None and quality is not None:  # NaN (no witness) is no flag
        flagged = np.nan_to_num(np.asarray(quality, np.float64), nan=1.0) < VALID_QUALITY
        beyond |= flagged & (per_scan[:, 0] > config.start_invalid_m)
    rows = np.flatnonzero(np.asarray(has_points, bool) & beyond)
    if len(rows) and config.min_matched > 0:  # open roads: the network reads a prior there, warped or not
        rows = rows[image_flow(pairs[rows], spec=spec).matched >= config.min_matched]
    return rows


def _accepted_sigma_and_quality(predictor, found: Refinement, ok, period, sigma, quality, rows, config) -> None:
    """In place: the sigmas and qualities of the accepted ``rows`` (the witness on their near pairs)."""
    own = None if found.sigma is None else found.sigma[ok] / period
    if predictor.witness:
        model_sigma = predictor.model_sigma
        fallback = None if model_sigma is None else np.array([[model_sigma.speed, model_sigma.yaw_rate]])
        flow = image_flow(found.near_pairs[ok], spec=predictor.spec)
        left = (found.motion[ok] - found.near_hypothesis[ok]) / period  # what the witness sees on the near pair
        quality[rows] = pair_quality(left, own if own is not None else fallback, period[:, 0], flow)
        own = honest_sigma(left, own, period[:, 0], flow) if own is not None and predictor.honest_sigma else own
    if sigma is not None and own is not None:
        sigma[rows] = config.sigma_factor * np.sqrt(own**2 + (0.5 * found.spread[ok] / period) ** 2)
