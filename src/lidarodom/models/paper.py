"""The paper's network, exactly as the paper's section II and docs/training.md fix it (paper section II, Figure 1).

Input (B, 2, 8, 300): channel 0 the image at t, channel 1 at t-1.

    conv 3x15x32 + ReLU + LRN   -> (32, 8, 300)
    conv 3x15x32 + ReLU + LRN   -> (32, 8, 300)
    max-pool 2x2 / 2            -> (32, 4, 150)
    conv 2x5x64 + ReLU + LRN    -> (64, 4, 150)
    conv 2x5x64 + ReLU + LRN    -> (64, 4, 150)
    max-pool 2x2 / 2            -> (64, 2, 75)
    flatten, FC 9600 -> 512 + ReLU, dropout 0.1, FC 512 -> 2

5,027,330 parameters for the paper's input.  The LRN constants are AlexNet's
(size 5, alpha 1e-4, beta 0.75, k 2); the paper does not give them (docs/training.md).
``sigma=True`` (not the paper's) adds two outputs, the log standard deviations of speed and
yaw rate, from a separate head on the FC layer's detached features (models/layers.py).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from lidarodom.models.layers import LocalResponseNorm, conv_same, make_sigma_head, n_outputs, run_head, with_sigma

__all__ = ["PaperNet"]


def _conv_block(c_in: int, c_out: int, kernel: tuple[int, int], lrn: dict) -> nn.Sequential:
    return nn.Sequential(conv_same(c_in, c_out, kernel), nn.ReLU(inplace=True), LocalResponseNorm(**lrn))


class PaperNet(nn.Module):
    """The paper's CNN; ``input_shape`` = (channels, rows, cols), rows and cols divisible by 4."""

    def __init__(
        self,
        input_shape: tuple[int, int, int] = (2, 8, 300),
        dropout: float = 0.1,
        lrn_size: int = 5,
        lrn_alpha: float = 1e-4,
        lrn_beta: float = 0.75,
        lrn_k: float = 2.0,
        sigma: bool = False,
        sigma_features: str = "detached",
    ) -> None:
        super().__init__()
        channels, rows, cols = (int(v) for v in input_shape)
        if rows % 4 or cols % 4:
            raise ValueError(f"PaperNet needs rows and columns divisible by 4 (two 2x2 pools), got {rows}x{cols}")
        lrn = {"size": lrn_size, "alpha": lrn_alpha, "beta": lrn_beta, "k": lrn_k}
        self.input_shape = (channels, rows, cols)
        self.features = nn.Sequential(
            _conv_block(channels, 32, (3, 15), lrn),
            _conv_block(32, 32, (3, 15), lrn),
            nn.MaxPool2d(2, 2),
            _conv_block(32, 64, (2, 5), lrn),
            _conv_block(64, 64, (2, 5), lrn),
            nn.MaxPool2d(2, 2),
        )
        flat = 64 * (rows // 4) * (cols // 4)  # 9,600 for (8, 300)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(flat, 512),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(512, n_outputs(sigma, sigma_features)),
        )
        self.sigma_head = make_sigma_head(sigma, sigma_features, 512)  # last: the layers above initialise as without it

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, hidden = run_head(self.head, self.features(x))  # (B, C, H, W) -> (B, 2)
        return with_sigma(out, hidden, self.sigma_head)
