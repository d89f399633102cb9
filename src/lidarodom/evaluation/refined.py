"""The network's estimates of a store's pairs refined on the raw scans: coarse to fine
(:mod:`lidarodom.inference.refine`), then registered (:mod:`lidarodom.inference.register`).

A store keeps data images, not scans; a refinement needs the raw points of each pair's scan
t-1, so they are read again from the source the store records (as KISS-ICP's are), and only
for the sequences that hold a pair beyond ``start_m`` a scan.  A sequence whose source is gone,
or a store built without one, keeps its plain estimates, and the summary says which.
"""

from __future__ import annotations

import logging

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import Store
from lidarodom.evaluation.baselines import scans_of
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.refine import refinable_rows, refine_estimates
from lidarodom.inference.register import accepted_motion, register_estimates

log = logging.getLogger(__name__)

SIMULATED = "sim"  # the format of a sequence simulated into the store: side files, its scans re-cast on reading

Estimates = tuple[np.ndarray, np.ndarray | None, np.ndarray]  # SI estimates (N, 2), sigmas (N, 2) or None, qualities

__all__ = ["refine_dataset", "register_dataset"]


def refine_dataset(
    predictor: Predictor,
    store: Store,
    dataset: PairDataset,
    plain: Estimates,
) -> tuple[Estimates, dict]:
    """``plain`` (estimates, sigmas or None, qualities; SI, in ``dataset``'s order) refined where
    the predictor's ``refine`` asks for it -> (the same three, a summary for metrics.json).

    The pairs are chosen on the stored images first (beyond ``start_m``, with lateral structure),
    so only the sequences that hold one are read again.  A mirrored dataset is refused: its
    mirrored images have no raw scans.
    """
    config = predictor.refine
    estimate, sigma, quality = (None if a is None else np.array(a) for a in plain)
    summary = {"refined": 0, "accepted": 0, "refused": 0, "steps": 0, "without_scans": []}
    if config is None or not config.enabled or len(dataset) == 0:
        return (estimate, sigma, quality), {**summary, "enabled": False}
    if dataset.mirror:
        raise ValueError(f"{store.root}: a mirrored dataset cannot be refined (its mirrored pairs have no raw scans)")
    periods, info = dataset.nominal_periods, dataset.pair_info()
    rows = _refinable(dataset, estimate, quality, periods, predictor, config)
    for name in dict.fromkeys(info["sequence"][rows].tolist()):
        part_rows = rows[info["sequence"][rows] == name]
        try:
            previous = _points_of_frames(store, name, info["frame_from"][part_rows])
        except (ValueError, OSError) as exc:
            log.warning("not refined: %s", exc)
            summary["without_scans"].append(name)
            continue
        pairs = dataset.get_batch(part_rows)[0].numpy()
        part = (estimate[part_rows], None if sigma is None else sigma[part_rows], quality[part_rows])
        gated = config.model_copy(update={"min_matched": 0})  # _refinable has applied the gate
        est, sig, q, steps, accepted = refine_estimates(predictor, pairs, previous, part, periods[part_rows], gated)
        estimate[part_rows], quality[part_rows] = est, q
        if sigma is not None:
            sigma[part_rows] = sig
        summary["refined"] += int((steps > 0).sum())
        summary["steps"] += int(steps.sum())
        summary["accepted"] += int(accepted.sum())
    summary["refused"] = summary["refined"] - summary["accepted"]
    return (estimate, sigma, quality), {**summary, "enabled": True, "config": config.model_dump()}


def _refinable(dataset: PairDataset, estimate, quality, periods: np.ndarray, predictor, config) -> np.ndarray:
    """The dataset's rows to refine, chosen on the stored images (in batches: a drive's images stay on disk)."""
    beyond = np.flatnonzero(estimate[:, 0] * periods > config.lowest_start_m)  # the images of these only
    chosen = []
    for a in range(0, len(beyond), 256):
        batch = beyond[a : a + 256]
        pairs = dataset.get_batch(batch)[0].numpy()
        per_scan, has_points = estimate[batch] * periods[batch, None], np.ones(len(batch), bool)
        keep = refinable_rows(pairs, per_scan, has_points, spec=predictor.spec, config=config, quality=quality[batch])
        chosen.append(batch[keep])
    return np.concatenate(chosen) if chosen else np.zeros(0, np.int64)


def _points_of_frames(store: Store, name: str, frames: np.ndarray) -> list[np.ndarray]:
    """The raw points (N, 3) of sequence ``name``'s ``frames``, re-read from its source, in their order."""
    wanted = {int(f) for f in frames}
    scans, _times, stored_frames = scans_of(store, name)
    found = {}
    for frame, points in zip(stored_frames, scans):
        if int(frame) in wanted:
            found[int(frame)] = np.asarray(points[:, :3], np.float32)
    return [found[int(f)] for f in frames]


def register_dataset(
    predictor: Predictor,
    store: Store,
    dataset: PairDataset,
    plain: Estimates,
) -> tuple[Estimates, dict]:
    """``plain`` (estimates, sigmas or None, qualities; SI, in ``dataset``'s order) with each pair
    registered on its raw scans, re-read from the store's sources one sequence at a time (one
    scan in memory besides the current) -> (the same three, a summary for metrics.json).

    A sequence whose scans cannot be read keeps all its estimates (none of its pairs is changed
    unless the whole sequence was read) and is named in ``without_scans``.  One simulated
    straight into the store (``simulate --store``, the demo) is named in ``simulated``: it holds
    no scans, and casting a whole drive's again would cost far more than the evaluation.
    """
    config = predictor.register
    estimate, sigma, quality = (None if a is None else np.array(a) for a in plain)
    summary = {"registered": 0, "accepted": 0, "refused": {}, "without_scans": [], "simulated": []}
    if config is None or not config.enabled or len(dataset) == 0:
        return (estimate, sigma, quality), {**summary, "enabled": False}
    if dataset.mirror:
        raise ValueError(f"{store.root}: a mirrored dataset cannot be registered (its mirrored pairs have no scans)")
    info, periods = dataset.pair_info(), dataset.nominal_periods
    for name in dict.fromkeys(info["sequence"].tolist()):
        if store.sequence(name).entry.get("format") == SIMULATED:  # its scans would be cast again: not worth it
            summary["simulated"].append(name)
            continue
        rows = np.flatnonzero(info["sequence"] == name)
        try:
            results = list(_registered_pairs(store, name, rows, (estimate, sigma, quality), info, periods, config))
        except (ValueError, OSError) as exc:
            log.warning("not registered: %s", exc)
            summary["without_scans"].append(name)
            continue
        for r, (est, sig, q, found) in results:  # the whole sequence was read: its pairs change now
            estimate[r], quality[r] = est, q
            if sigma is not None:
                sigma[r] = sig
            summary["registered"] += 1
            summary["accepted"] += int(found.accepted)
            if not found.accepted:
                summary["refused"][found.reason] = summary["refused"].get(found.reason, 0) + 1
    return (estimate, sigma, quality), {**summary, "enabled": True, "config": config.model_dump()}


def _registered_pairs(store, name, rows, arrays, info, periods, config):
    """(row, (estimate, sigma or None, quality, registration)) of each pair of sequence ``name`` whose two
    frames are consecutive scans of its source; ``arrays`` are not written to."""
    estimate, sigma, quality = arrays
    row_of = {(int(info["frame_from"][r]), int(info["frame_to"][r])): int(r) for r in rows}
    scans, _times, frames = scans_of(store, name)
    previous, previous_frame, before = None, None, None  # before: the accepted registration of the pair ending there
    for frame, points in zip(frames, scans):
        r = row_of.get((previous_frame, int(frame))) if previous is not None else None
        found = None
        if r is not None:
            part = (estimate[r : r + 1], None if sigma is None else sigma[r : r + 1], quality[r : r + 1])
            dt = np.array([info["t_to"][r] - info["t_from"][r]], np.float64)
            est, sig, q, (found,) = register_estimates(
                [previous], [points], part, dt, config, before, periods=periods[r : r + 1]
            )
            yield r, (est[0], None if sig is None else sig[0], q[0], found)
        previous, previous_frame = points, int(frame)
        before = None if found is None else accepted_motion(found)
