"""OdoNet: our improved variant of the paper's network (docs/training.md).

Same receptive-field layout as the paper (two 3x15 convolutions, pool, two 2x5
convolutions, pool, FC), with the changes that made it train faster and generalise
better on the simulated drives:

* BatchNorm after each convolution instead of LRN: ~1.7x faster per step and
  well-conditioned at learning rates 100x the paper's (one-cycle to 2e-3).
* ``diff_channel``: the difference image (t minus t-1) is added as a third input
  channel; motion is in the change between the scans, and handing it over directly
  spares the first layer from learning to subtract.
* ``extra_pool``: a third 2x2 max-pool (over columns only when there are too few
  rows) shrinks the FC input 2-4x: fewer parameters to over-fit a single drive.
* ``early_pool``: the first 2x2 max-pool right after the first convolution instead of the
  second, so the second 3x15 convolution (most of the operations) runs at half resolution.
* ``sigma``: two more outputs, the log standard deviation of each estimate (heteroscedastic,
  trained with a Gaussian negative log-likelihood; docs/training.md, "Uncertainty"), from a
  separate head on the FC layer's detached features (``sigma_features``, models/layers.py).
* Input shape comes from the ImageSpec: (2, 16, 300) for ``vlp16_rows`` or
  (2, 8, 360) for ``full360`` work unchanged.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from lidarodom.models.layers import bn_conv, make_sigma_head, n_outputs, run_head, with_sigma

__all__ = ["OdoNet"]


def _pool_kernel(rows: int, cols: int) -> tuple[int, int]:
    return (2 if rows >= 2 and rows % 2 == 0 else 1, 2 if cols % 2 == 0 else 1)


class OdoNet(nn.Module):
    """BatchNorm CNN for (speed, yaw rate); ``input_shape`` = (2, rows, cols) of the ImageSpec."""

    def __init__(
        self,
        input_shape: tuple[int, int, int] = (2, 8, 300),
        width: int = 32,
        fc: int = 512,
        dropout: float = 0.3,
        diff_channel: bool = True,
        extra_pool: bool = True,
        sigma: bool = False,
        early_pool: bool = False,
        sigma_features: str = "detached",
    ) -> None:
        super().__init__()
        channels, rows, cols = (int(v) for v in input_shape)
        self.input_shape, self.diff_channel = (channels, rows, cols), bool(diff_channel)
        c_in = channels + (1 if diff_channel else 0)
        layers: list[nn.Module] = [bn_conv(c_in, width, (3, 15))]
        if early_pool:  # the second wide convolution at half resolution: ~1/4 of its operations
            rows, cols = self._pool(layers, rows, cols)
        layers += [bn_conv(width, width, (3, 15))]
        if not early_pool:
            rows, cols = self._pool(layers, rows, cols)
        layers += [bn_conv(width, 2 * width, (2, 5)), bn_conv(2 * width, 2 * width, (2, 5))]
        rows, cols = self._pool(layers, rows, cols)
        if extra_pool:
            layers += [bn_conv(2 * width, 2 * width, (2, 5))]
            rows, cols = self._pool(layers, rows, cols)
        self.features = nn.Sequential(*layers)
        flat = 2 * width * rows * cols  # 64 * 1 * 37 = 2,368 for (8, 300) with extra_pool
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(dropout / 2),
            nn.Linear(flat, fc),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(fc, n_outputs(sigma, sigma_features)),
        )
        self.sigma_head = make_sigma_head(sigma, sigma_features, fc)  # last: the layers above initialise as without it

    @staticmethod
    def _pool(layers: list[nn.Module], rows: int, cols: int) -> tuple[int, int]:
        kernel = _pool_kernel(rows, cols)
        layers.append(nn.MaxPool2d(kernel, kernel, ceil_mode=False))
        return rows // kernel[0], cols // kernel[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.diff_channel:
            x = torch.cat([x, x[:, :1] - x[:, 1:2]], dim=1)  # (B, 2, H, W) -> (B, 3, H, W)
        out, hidden = run_head(self.head, self.features(x))  # (B, 2), or (B, 4) with a shared sigma head
        return with_sigma(out, hidden, self.sigma_head)
