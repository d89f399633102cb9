"""Speed and yaw rate from pairs of data images with a trained network (SI out).

``Predictor.from_checkpoint("RUN/best.pt")`` is all a user needs: the checkpoint
holds the model, its ImageSpec and the target normalisation.  ``mirror=True``
averages each prediction with the un-mirrored prediction of the mirrored pair
(speed kept, yaw rate negated), which cancels any left/right bias of the network.
"""

from __future__ import annotations

import os

import numpy as np
import torch
import torch.nn as nn

from lidarodom.checkpoint import Checkpoint, build_model, load_checkpoint
from lidarodom.dataset import PairDataset, check_spec
from lidarodom.image import ImageSpec

__all__ = ["Predictor"]


class Predictor:
    """A network plus the spec it reads and the normalisation of its outputs."""

    def __init__(self, model: nn.Module, spec: ImageSpec, target_mean, target_std, *,
                 device: str | torch.device = "cpu", mirror: bool = False) -> None:
        self.model, self.spec, self.mirror = model, spec, bool(mirror)
        self.device = torch.device(device)
        self.mean = torch.as_tensor(target_mean, dtype=torch.float32, device=self.device)
        self.std = torch.as_tensor(target_std, dtype=torch.float32, device=self.device)

    @classmethod
    def from_checkpoint(cls, ckpt: Checkpoint | str | os.PathLike, *, device: str | torch.device = "cpu",
                        mirror: bool = False) -> "Predictor":
        ckpt = ckpt if isinstance(ckpt, Checkpoint) else load_checkpoint(ckpt)
        return cls(build_model(ckpt, device=device), ckpt.image_spec, ckpt.target_mean, ckpt.target_std,
                   device=device, mirror=mirror)

    @torch.inference_mode()
    def predict_batch(self, x: torch.Tensor | np.ndarray) -> np.ndarray:
        """x (B, 2, H, W) or (2, H, W) pairs -> (B, 2) float64 (speed m/s, yaw rate rad/s)."""
        x = torch.as_tensor(x, dtype=torch.float32)
        x = x[None] if x.ndim == 3 else x
        if tuple(x.shape[2:]) != self.spec.shape:
            raise ValueError(f"input images {tuple(x.shape[2:])} do not match the model's spec "
                             f"{self.spec.name!r} {self.spec.shape}")
        x = x.to(self.device)
        was_training = self.model.training
        self.model.eval()
        try:
            out = self._si(self.model(x))  # (B, 2) m/s, rad/s
            if self.mirror:  # the mirrored world turns the other way: negate yaw rate in SI, not standardised
                out = 0.5 * (out + self._si(self.model(x.flip(-1))) * torch.tensor([1.0, -1.0], device=self.device))
        finally:
            self.model.train(was_training)
        return out.double().cpu().numpy()

    def _si(self, standardised: torch.Tensor) -> torch.Tensor:
        return standardised.float() * self.std + self.mean

    def predict_dataset(self, dataset: PairDataset, *, batch_size: int = 512) -> np.ndarray:
        """Predictions (len(dataset), 2) in SI, in the dataset's sample order."""
        check_spec(self.spec, dataset.spec)
        out = np.empty((len(dataset), 2))
        for a in range(0, len(dataset), batch_size):
            x, _ = dataset.get_batch(np.arange(a, min(a + batch_size, len(dataset))))
            out[a:a + len(x)] = self.predict_batch(x)
        return out
