"""Validation of a training run (rank 0, after every epoch): the metrics row of ``RUN/metrics.jsonl``."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn as nn

from lidarodom.data.dataset import PairDataset
from lidarodom.evaluation.metrics import motion_calibration, motion_metrics, to_report_units
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.uncertainty import SIGMA_SCALE_KEYS, fit_sigma_scale
from lidarodom.training.config import TrainConfig

__all__ = ["validate"]


def validate(
    core: nn.Module, val_ds: PairDataset, mean: torch.Tensor, std: torch.Tensor, device, cfg: TrainConfig
) -> dict:
    """Validation metrics (rank 0): RMS etc. in report units plus the standardised MSE score.

    A network with a sigma head also gets its sigma factors fitted here (the scale that
    makes its sigmas the maximum-likelihood ones on this validation drive: they travel with
    the checkpoint) and its calibration after that scale.
    """
    predictor = Predictor(
        core,
        spec=val_ds.spec,
        target_mean=mean,
        target_std=std,
        device=device,
        mirror=cfg.run.eval_mirror,
        honest_sigma=False,  # the sigma factors fitted here scale the head's own sigmas
        witness=False,  # no quality needed here: the witness's time stays out of every epoch
    )
    pred, sigma = predictor.predict_dataset(val_ds, batch_size=cfg.data.eval_batch_size, return_sigma=True)
    truth = val_ds.labels.astype(np.float64)
    std = std.cpu().numpy()
    rep = to_report_units(motion_metrics(pred, truth))
    weights = np.asarray(cfg.optim.target_weights)  # the training loss's, so that best.pt is its best
    score = float(np.mean(((pred - truth) / std) ** 2 * weights)) if len(truth) else math.nan
    row = {
        "val_loss": score,
        "val_rms_speed_kmh": rep["speed_kmh"]["rms"],
        "val_rms_yaw_degs": rep["yaw_rate_degs"]["rms"],
        "val_mae_speed_kmh": rep["speed_kmh"]["mae"],
        "val_mae_yaw_degs": rep["yaw_rate_degs"]["mae"],
    }
    if sigma is None or not len(truth):
        return row
    return row | _sigma_row(pred, sigma, truth, cfg.optim.sigma_calibration)


def _sigma_row(pred: np.ndarray, sigma: np.ndarray, truth: np.ndarray, method: str) -> dict:
    """The validation-fitted sigma factors, and the calibration they give (the coverage shares)."""
    scale = fit_sigma_scale(pred - truth, sigma, method=method)
    calibration = motion_calibration(pred, sigma * scale, truth)
    row = dict(zip(SIGMA_SCALE_KEYS, map(float, scale)))
    for key, name in (("speed", "speed"), ("yaw_rate", "yaw")):
        row[f"val_within_1sigma_{name}"] = calibration[key]["within_1sigma"]
        row[f"val_within_2sigma_{name}"] = calibration[key]["within_2sigma"]
    return row
