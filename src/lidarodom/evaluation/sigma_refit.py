"""Refit a sigma head's factors on held-out data with ground truth: ``lidarodom calibrate``.

The trainer fits the factors on its validation split (docs/training.md, "Uncertainty"),
which is the training drive's own town and sensor.  On another domain (a real sensor, a
place unlike the training's) the errors are larger and the sigmas promise too much; a
filter fusing them would trust the network more than it should.  Given a few hundred
held-out transitions of that domain with ground truth, this refits the two factors there
(the network and its estimates stay as they are) and writes a new checkpoint, whose
metrics record what the factors were fitted on.  The data must be held out: transitions
the model trained on would shrink the sigmas.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.errors import LidarodomError
from lidarodom.evaluation.metrics import motion_calibration
from lidarodom.evaluation.run import check_image_rows, check_sensors, open_or_build_store, trained_on
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.uncertainty import (
    SIGMA_CALIBRATION_METHODS,
    SIGMA_SCALE_KEYS,
    fit_sigma_scale,
    sigma_from_metrics,
    sigma_scale_from_metrics,
)
from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint
from lidarodom.units import SI_TO_REPORT

__all__ = ["MIN_CALIBRATION_PAIRS", "RecalibrateError", "RecalibrationResult", "factor_table", "recalibrate_sigma"]

# The fewest transitions the factors are fitted on: the 2-sigma share of 100 errors is known to about
# +-2 %, and neighbouring transitions' errors are correlated, so fewer would fit noise.  One minimum
# for every data set (it used to refuse 1 transition and fit 39).
MIN_CALIBRATION_PAIRS = 100

log = logging.getLogger(__name__)


class RecalibrateError(LidarodomError, ValueError):
    """The factors cannot be refitted as asked; the message names the file, sequence or flag."""


@dataclass
class RecalibrationResult:
    path: Path  # the checkpoint written
    pairs: int  # transitions the factors were fitted on
    scale_before: tuple[float, float]  # (speed, yaw rate)
    scale_after: tuple[float, float]
    before: dict  # motion_calibration of the data with the old factors
    after: dict  # and with the new ones


def factor_table(result: RecalibrationResult, data) -> dict:
    """The factors before and after, with the share of errors within 1σ and 2σ of each: a table's title,
    headers, rows (text) and right-justified columns."""
    rows = []
    for i, (key, label) in enumerate((("speed", "speed"), ("yaw_rate", "yaw rate"))):
        for when, scale, cal in (
            ("before", result.scale_before, result.before),
            ("after", result.scale_after, result.after),
        ):
            c = cal[key]
            rows.append(
                (f"{label}, {when}", f"{scale[i]:.3f}", f"{c['within_1sigma']:.0%}", f"{c['within_2sigma']:.0%}")
            )
    title = f"sigma factors fitted on {result.pairs} transitions of {data}"
    return {"title": title, "headers": ("", "factor", "within 1σ", "within 2σ"), "rows": rows, "right": True}


def recalibrate_sigma(
    checkpoint: str | os.PathLike,
    data: str | os.PathLike,
    out: str | os.PathLike,
    *,
    roles: list[str] | None = None,
    method: str = "two_sigma",
    mirror: bool = False,
    any_sensor: bool = False,
) -> RecalibrationResult:
    """Fit ``checkpoint``'s sigma factors on ``data`` (a store or a recording; ``roles``: only those) into ``out``."""
    if method not in SIGMA_CALIBRATION_METHODS:  # before any work: predicting can take minutes
        raise RecalibrateError(f"--method {method!r}: choose one of {', '.join(SIGMA_CALIBRATION_METHODS)}")
    ckpt = load_checkpoint(checkpoint)
    if not ckpt.model_kwargs.get("sigma"):
        raise RecalibrateError(f"{checkpoint}: the model has no sigma head (model.kwargs.sigma); nothing to calibrate")
    predictor = Predictor.from_checkpoint(ckpt, mirror=mirror, source=checkpoint)
    predictor.honest_sigma = False  # the factors scale the head's own sigmas; the widening comes after
    predictor.witness = False  # nor is a quality needed
    with tempfile.TemporaryDirectory(prefix="lidarodom-calibrate-") as tmp:
        store = open_or_build_store(data, ckpt.image_spec, Path(tmp))
        for warning in check_sensors(ckpt, store, any_sensor=any_sensor):
            log.warning("%s", warning)
        _refuse_training_data(ckpt.split, store, roles)
        dataset = PairDataset(store, roles=roles, mirror=False, spec=ckpt.image_spec)
        check_image_rows(dataset)  # the data half of the sensor rule, as evaluate and predict apply it
        n = len(dataset)
        if n < MIN_CALIBRATION_PAIRS:  # before predicting: that is the work
            raise RecalibrateError(
                f"{data}: {n} transition{'' if n == 1 else 's'} with ground truth"
                f"{f' in roles {roles}' if roles else ''}; fitting the sigma factors needs at least "
                f"{MIN_CALIBRATION_PAIRS} held-out pairs (a few hundred are better): give more held-out data"
            )
        pred, sigma = predictor.predict_dataset(dataset, return_sigma=True)
        truth = dataset.labels.astype(np.float64)
    before = np.asarray(sigma_scale_from_metrics(ckpt.metrics))
    raw = sigma / before  # (N, 2) the head's own sigmas in SI
    after = fit_sigma_scale(pred - truth, raw, method=method)
    record = {
        "data": str(data),
        "roles": roles,
        "pairs": len(truth),
        "method": method,
        "mirror": mirror,
        "scale_before": before.tolist(),
        "scale_after": after.tolist(),
    }
    metrics = {**ckpt.metrics, **dict(zip(SIGMA_SCALE_KEYS, map(float, after))), "sigma_recalibration": record}
    # A weight average has no validation RMS (the constant sigma writers fall back on): its RMS
    # on this held-out data stands in for it.
    if sigma_from_metrics(ckpt.metrics) is None:
        rms = np.sqrt(np.mean((pred - truth) ** 2, axis=0)) * SI_TO_REPORT
        metrics.update(val_rms_speed_kmh=float(rms[0]), val_rms_yaw_degs=float(rms[1]))
    path = save_checkpoint(dataclasses.replace(ckpt, metrics=metrics), out)
    return RecalibrationResult(
        path,
        len(truth),
        tuple(before.tolist()),
        tuple(after.tolist()),
        motion_calibration(pred, raw * before, truth),
        motion_calibration(pred, raw * after, truth),
    )


def _refuse_training_data(split: dict, store, roles: list[str] | None) -> None:
    """RecalibrateError when a chosen sequence is one the model trained on (the same sequence key)."""
    split = split or {}
    for seq in store.sequences:
        if roles and seq.role not in roles:
            continue
        if trained_on(split, seq):
            raise RecalibrateError(
                f"{store.root}: sequence {seq.name} is one the model trained on; fitting the sigmas on it would "
                "make them too small. Give held-out data, or --role to choose the held-out sequences"
            )
