"""The quality of an estimate: is there motion evidence in the pair, and does it agree with the network?

A network is confidently wrong where its input is unlike training: a pair moving further per
scan than any training pair (it saturates, BENCHMARKS.md "The speed envelope"), a scan paired
with an unrelated one, or a scene with little lateral structure.  Its sigma head cannot see that:
it learned sigmas on the inputs it knows.  So a second, classical witness reads the pair itself:

* **Column matching** (:func:`image_flow`).  In each sector of the data image, every pixel of
  the scan at t is matched to the scan at t-1 over column shifts of up to ``max_shift``
  columns (the mean absolute difference of log range in a window of ``window`` columns, with a
  parabola for the sub-column minimum).  A pixel counts where its row has structure there (the
  log range changes along the row) and its best shift is distinct (its cost under half the
  median over shifts).  A pixel whose best shift is at the edge of the search counts as out of
  range.
* **The planar motion it implies.**  A static point at azimuth ``a`` and horizontal range ``r``
  moves by ``v P sin(a) / r - w P`` radians of azimuth between scans ``P`` seconds apart
  (x forward, y left; docs/conventions.md).  A least-squares fit over the matched pixels,
  twice, with the outliers of the first (movers, mismatches) dropped, gives the motion per scan
  (``v P``, ``w P``) and its standard error.

:func:`pair_quality` turns the witness into a quality in [0, 1]: the evidence (how many pixels
matched, how many fell outside the search), times the agreement of the network's estimate with
the witness, counted in their combined standard errors.  :func:`honest_sigma` widens the
network's sigma by the disagreement and by the missing evidence.  docs/realtime.md, "How
quality is measured", has the definitions and the constants; BENCHMARKS.md the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lidarodom.image import ImageSpec
from lidarodom.inference._match_kernel import flow_pair

__all__ = ["PairFlow", "honest_sigma", "image_flow", "pair_quality"]

MAX_SHIFT = 30  # columns searched each way: 30 deg at the paper spec's 1-degree columns
WINDOW = 5  # columns of the matching window
TEXTURE_MIN = 0.015  # normalised log range per column (about 7 % of range at 1 m..100 m)
DISTINCT_RATIO = 0.5  # a match counts where its cost is under this share of the median over shifts
EVIDENCE_PIXELS = 40.0  # matched pixels for an evidence of 1 - 1/e
AGREEMENT_Z = 4.0  # network - witness disagreement, in combined sigmas, that halves the quality
RESIDUAL_COLUMNS = 3.0  # RMS residual of the fit [columns] that halves the evidence
FULL_EVIDENCE = 0.8  # evidence from which a sigma is not widened for want of it
MIN_EVIDENCE = 0.05  # sigmas are widened at most 1 / MIN_EVIDENCE times for want of evidence
SHIFT_NOISE = 0.35  # columns: the matching's own noise per pixel (the fit's residual floor)
# The witness's own error per scan (m, rad), base and per column of fit residual: measured on the
# validation town (the demo preset, seed 1; docs/realtime.md, "How quality is measured")
WITNESS_SE_BASE = np.array([0.033, 0.0014])
WITNESS_SE_PER_COLUMN = np.array([0.042, 0.0024])


@dataclass(frozen=True)
class PairFlow:
    """The witness of a batch of pairs, per scan at their period (not per second)."""

    motion: np.ndarray  # (B, 2): v P [m] and w P [rad] of the fit; NaN where too few pixels matched
    motion_se: np.ndarray  # (B, 2): their standard errors; inf where too few pixels matched
    matched: np.ndarray  # (B,) pixels used in the fit (the inliers)
    out_of_range: np.ndarray  # (B,) share of structured pixels whose best shift is at the search's edge
    residual: np.ndarray  # (B,) RMS residual of the fit's pixels [columns]; inf where too few matched
    inlier_share: np.ndarray  # (B,) the fit's pixels over the matched ones


def image_flow(pairs: np.ndarray, *, spec: ImageSpec, max_shift: int = MAX_SHIFT, window: int = WINDOW) -> PairFlow:
    """The witness (:class:`PairFlow`) of pairs (B, 2, H, W) of ``spec`` (channel 0 = t, 1 = t-1)."""
    x = np.asarray(pairs, np.float32)
    if x.ndim != 4 or x.shape[1:] != (2, *spec.shape):
        raise ValueError(
            f"pairs {x.shape} do not match the spec {spec.name!r}: expected (B, 2, {spec.shape[0]}, {spec.shape[1]})"
        )
    if not (max_shift >= 1 and window >= 1):
        raise ValueError(f"max_shift and window must be >= 1, got {max_shift}, {window}")
    b = len(x)
    motion, se = np.full((b, 2), np.nan), np.full((b, 2), np.inf)
    matched, out_of_range = np.zeros(b, np.int64), np.zeros(b)
    residual, inlier_share = np.full(b, np.inf), np.zeros(b)
    cw = math.radians(spec.column_width_deg)
    lever_of_range = np.sin(np.radians(spec.column_centres_deg()))[None, :] * (
        1.0 / np.cos(np.radians(spec.row_centres_deg()))[:, None]
    )  # (H, W): sin(azimuth) / cos(elevation); divided by the range below
    edges = np.concatenate([[0], np.cumsum(spec.sector_columns)]).astype(np.int64)
    span = math.log(spec.r_max / spec.r_min)
    fit = np.zeros(8)
    for k in range(b):
        t, p = np.ascontiguousarray(x[k, 0]), np.ascontiguousarray(x[k, 1])
        flow_pair(
            t, p, edges, lever_of_range, spec.r_min, span, cw, max_shift, window, TEXTURE_MIN, DISTINCT_RATIO, fit
        )
        out_of_range[k] = fit[6]
        if fit[4] >= 6:
            motion[k], se[k], matched[k], residual[k] = fit[:2], fit[2:4], int(fit[4]), fit[5]
        inlier_share[k] = matched[k] / max(fit[7], 1.0)
    floor = SHIFT_NOISE * cw  # a fit over few pixels can look exact: its error never below one pixel's noise
    se = np.sqrt(se**2 + (floor / np.sqrt(np.maximum(matched, 1)))[:, None] ** 2)
    return PairFlow(motion, se, matched, out_of_range, residual, inlier_share)


def _evidence(flow: PairFlow) -> np.ndarray:
    """(B,) in [0, 1]: enough matched pixels, on one planar motion (a small residual), inside the search."""
    enough = 1.0 - np.exp(-flow.matched / EVIDENCE_PIXELS)
    coherent = 1.0 / (1.0 + (flow.residual / RESIDUAL_COLUMNS) ** 2)
    return enough * coherent * (1.0 - np.clip(flow.out_of_range, 0.0, 1.0))


def _witness_sigma(flow: PairFlow) -> np.ndarray:
    """(B, 2) standard error of the witness per scan (m, rad): its fit's, and what its residual says."""
    measured = WITNESS_SE_BASE[None, :] + WITNESS_SE_PER_COLUMN[None, :] * np.minimum(flow.residual, 1e6)[:, None]
    return np.sqrt(flow.motion_se**2 + measured**2)


def _agreement(per_scan: np.ndarray, sigma_per_scan: np.ndarray, flow: PairFlow) -> tuple[np.ndarray, np.ndarray]:
    """(B,) agreement in (0, 1] of the network with the witness, and (B, 2) their gap per scan (0 without one)."""
    gap = np.abs(per_scan - flow.motion)
    gap = np.where(np.isfinite(gap), gap, 0.0)  # no witness: no disagreement, only no evidence
    z = (gap / np.sqrt(_witness_sigma(flow) ** 2 + sigma_per_scan**2)).max(axis=1)
    return 1.0 / (1.0 + (z / AGREEMENT_Z) ** 2), gap


def _per_scan(estimate, sigma, period) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    est = np.asarray(estimate, np.float64).reshape(-1, 2)
    p = np.broadcast_to(np.asarray(period, np.float64).reshape(-1), (len(est),))[:, None]
    sig = np.zeros_like(est) if sigma is None else np.asarray(sigma, np.float64).reshape(-1, 2)
    return est * p, np.where(np.isfinite(sig), sig, 0.0) * p, p


def pair_quality(estimate: np.ndarray, sigma: np.ndarray | None, period, flow: PairFlow) -> np.ndarray:
    """Quality (B,) in [0, 1] of estimates (B, 2) SI with sigmas (B, 2) SI (or None) at ``period`` s:
    the witness's evidence times the network's agreement with it."""
    per_scan, sigma_per_scan, _ = _per_scan(estimate, sigma, period)
    agreement, _ = _agreement(per_scan, sigma_per_scan, flow)
    return np.clip(_evidence(flow) * agreement, 0.0, 1.0)


def honest_sigma(estimate: np.ndarray, sigma: np.ndarray, period, flow: PairFlow) -> np.ndarray:
    """Sigmas (B, 2) SI widened where the witness disagrees or there is little evidence.

    The gap to the witness adds in quadrature, weighted by how far it is beyond their combined
    noise (the network is the one that saturates); weak evidence divides (no structure, no knowing).
    """
    per_scan, sigma_per_scan, p = _per_scan(estimate, sigma, period)
    agreement, gap = _agreement(per_scan, sigma_per_scan, flow)
    widened = np.sqrt(sigma_per_scan**2 + (1.0 - agreement)[:, None] * gap**2)
    evidence = np.clip(_evidence(flow) / FULL_EVIDENCE, MIN_EVIDENCE, 1.0)
    raw = np.asarray(sigma, np.float64).reshape(-1, 2)
    return np.where(np.isfinite(raw), widened / evidence[:, None] / p, raw)  # a broken sigma stays broken
