"""CorrNet: a network built for motion, not places (docs/training.md, "Generalisation").

The pair is split into its two lateral sectors, each seen front to rear (the right
sector is flipped), so that mirroring the world (docs/conventions.md: a flip of the columns, yaw
negated) only swaps the two sector views.  Per sector view:

* **Encoder.** The images at t and t-1 go through the same small encoder (two 3x7
  convolutions, BatchNorm, ReLU) at full resolution.
* **Correlation.** At every pixel, the channel mean of the product of the features at t
  with those at t-1 shifted by d columns, d = -max_shift..max_shift (zero padded at the
  sector's ends): 2 max_shift + 1 channels that say how far the scene moved, whatever it
  looks like.
* **Coarse correlation** (``coarse`` = k > 0, for motion beyond ``max_shift`` columns per scan:
  fast driving, slow scan rates).  The same correlation on the encoder features averaged over
  k columns, over ``coarse_shift`` coarse columns each way (k x ``coarse_shift`` degrees at the
  paper spec: 6 x 12 = 72), joins the trunk after its first pool (averaged over rows, repeated
  over columns to that resolution).  Its weights in the trunk start at zero
  (:func:`grow_coarse`), so a network grown from one without it starts with its estimates.
* **Range.** The log-range image at t is appended (``range_channel``): a column shift
  is an angle, and the same angle is a longer distance further away.  With ``flow``,
  three more channels: the soft-argmax shift of the correlation, that shift times the
  range in metres (a distance: what a shift means for the speed) and sin(azimuth) of
  each column.
* **Trunk.** Four 3x5 convolutions (width, width, 2 width, 2 width channels) with
  BatchNorm, ReLU and two 2x2 max-pools (after the second and the fourth; with
  ``early_pool`` after the first and the third, which costs ~40 % fewer operations).
* **Sector pooling.** Per sector view the mean and the max of each channel over rows
  and columns: no weight is tied to a position in the image, so a place seen in
  training is no shortcut.
* **Head.** FC (2 sectors x 2 x 2 width -> fc) -> ReLU -> dropout -> FC (fc -> 2).  With
  ``symmetric`` the head sees (left, right) and (right, left) and returns the mean of
  the speeds and half the difference of the yaw rates, so that
  ``model(mirror(x)) == (speed, -yaw rate)`` exactly (up to float rounding), and
  test-time mirror averaging changes nothing.
* **Sigma** (``sigma=True``): two more outputs, the log standard deviation of speed and of
  yaw rate, from a separate head on the head's detached hidden layer (``sigma_features``,
  models/layers.py; mirror-invariant: averaged over both orders, not differenced).

Sectors are the two halves of the columns (``input_shape[2]`` must be even): the
``paper``, ``vlp16_rows``, ``half_degree`` and ``full360`` specs all are left half / right
half.  Everything exports to ONNX opset 17 (Slice, Mul, ReduceMean, Concat, Conv, ...).
"""

from __future__ import annotations

import math
from typing import cast

import torch
import torch.nn as nn
import torch.nn.functional as F

from lidarodom.models.layers import bn_conv, make_sigma_head, n_outputs, run_head, with_sigma

__all__ = ["CorrNet", "grow_coarse"]


def _pool_kernel(rows: int, cols: int) -> tuple[int, int]:
    return (2 if rows >= 2 else 1, 2 if cols >= 2 else 1)


class CorrNet(nn.Module):
    """Correlation over column shifts + sector pooling; ``input_shape`` = (2, rows, cols) of the ImageSpec."""

    shifts: torch.Tensor  # buffers (register_buffer), declared for type checkers
    sin_azimuth: torch.Tensor

    def __init__(
        self,
        input_shape: tuple[int, int, int] = (2, 8, 300),
        enc_width: int = 16,
        max_shift: int = 12,
        width: int = 32,
        fc: int = 128,
        dropout: float = 0.1,
        range_channel: bool = True,
        flow: bool = False,
        symmetric: bool = True,
        pool: str = "meanmax",
        early_pool: bool = False,
        sector_deg: tuple[float, float] = (15.0, 165.0),
        r_min: float = 1.0,
        r_max: float = 100.0,
        sigma: bool = False,
        sigma_features: str = "detached",
        coarse: int = 0,
        coarse_shift: int = 12,
    ) -> None:
        super().__init__()
        channels, rows, cols = (int(v) for v in input_shape)
        if channels != 2 or cols % 2:
            raise ValueError(f"CorrNet needs input (2, rows, an even number of columns), got {tuple(input_shape)}")
        if pool not in ("meanmax", "mean", "max"):
            raise ValueError(f"pool must be meanmax, mean or max, got {pool!r}")
        self.input_shape = (channels, rows, cols)
        self.max_shift, self.range_channel, self.flow = int(max_shift), bool(range_channel), bool(flow)
        self.symmetric, self.pool = bool(symmetric), pool
        self.log_span, self.r_min = math.log(r_max / r_min), float(r_min)
        half = cols // 2
        self.coarse, self.coarse_shift = int(coarse), int(coarse_shift)
        if self.coarse < 0 or (self.coarse and (half % self.coarse or self.coarse_shift < 1)):
            raise ValueError(
                f"coarse must be 0 or divide the {half} columns of a sector, and coarse_shift >= 1; "
                f"got coarse={coarse}, coarse_shift={coarse_shift}"
            )
        self.encoder = nn.Sequential(bn_conv(1, enc_width, (3, 7)), bn_conv(enc_width, enc_width, (3, 7)))
        self.register_buffer("shifts", torch.arange(-self.max_shift, self.max_shift + 1, dtype=torch.float32))
        # sin(azimuth) of each column of a sector view, front to rear
        az = torch.linspace(sector_deg[0], sector_deg[1], half + 1)
        centres = torch.deg2rad(0.5 * (az[:-1] + az[1:]))
        self.register_buffer("sin_azimuth", torch.sin(centres).reshape(1, 1, 1, half))
        self.sharpness = nn.Parameter(torch.tensor(10.0)) if self.flow else None
        c_in = 2 * self.max_shift + 1 + (1 if self.range_channel else 0) + (3 if self.flow else 0)
        extra = 2 * self.coarse_shift + 1 if self.coarse else 0  # coarse channels, joined after the first pool
        layers: list[nn.Module] = [bn_conv(c_in, width, (3, 5))]
        if early_pool:  # only the first trunk convolution at full resolution: ~40 % fewer operations
            rows, half = self._pool(layers, rows, half)
        self.coarse_at = len(layers)
        layers += [bn_conv(width + (extra if early_pool else 0), width, (3, 5))]
        if not early_pool:
            rows, half = self._pool(layers, rows, half)
            self.coarse_at = len(layers)
        layers += [bn_conv(width + (0 if early_pool else extra), 2 * width, (3, 5))]
        if early_pool:
            rows, half = self._pool(layers, rows, half)
        layers += [bn_conv(2 * width, 2 * width, (3, 5))]
        if not early_pool:
            self._pool(layers, rows, half)
        self.trunk = nn.Sequential(*layers)
        self._coarse_rows, self._coarse_repeat = 0, 0
        if self.coarse:
            pooled_rows, pooled_cols = self._first_pool_shape(layers, int(input_shape[1]), cols // 2)
            self._coarse_rows = int(input_shape[1]) // pooled_rows
            self._coarse_repeat = pooled_cols // (cols // 2 // self.coarse)
            if self._coarse_repeat < 1 or pooled_cols % (cols // 2 // self.coarse):
                raise ValueError(f"coarse={coarse}: its {cols // 2 // self.coarse} columns do not tile {pooled_cols}")
        stats = 2 if pool == "meanmax" else 1
        self.head = nn.Sequential(
            nn.Linear(2 * stats * 2 * width, fc),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(fc, n_outputs(sigma, sigma_features)),
        )
        self.sigma_head = make_sigma_head(sigma, sigma_features, fc)  # last: the layers above initialise as without it

    @staticmethod
    def _first_pool_shape(layers: list[nn.Module], rows: int, cols: int) -> tuple[int, int]:
        pool = next(layer for layer in layers if isinstance(layer, nn.MaxPool2d))
        kr, kc = cast(tuple[int, int], pool.kernel_size)  # _pool always gives a pair
        return rows // kr, cols // kc

    @staticmethod
    def _pool(layers: list[nn.Module], rows: int, cols: int) -> tuple[int, int]:
        kernel = _pool_kernel(rows, cols)
        layers.append(nn.MaxPool2d(kernel, kernel))
        return rows // kernel[0], cols // kernel[1]

    def sector_views(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 2, H, W) -> (2B, 2, H, W/2): the left sectors, then the right ones flipped (front to rear)."""
        half = self.input_shape[2] // 2  # a Python int: static slices in the ONNX graph
        return torch.cat([x[..., :half], torch.flip(x[..., half:], dims=[-1])], dim=0)

    def correlation(self, ft: torch.Tensor, fp: torch.Tensor, max_shift: int | None = None) -> torch.Tensor:
        """(N, C, H, W) features at t and t-1 -> (N, 2D+1, H, W): channel mean of ft(w) * fp(w - d).

        One slice, product and mean per shift (a one-hot depthwise convolution making all shifted
        copies at once was measured 1.5-2x slower, in torch and in ONNX Runtime).
        """
        d, width = self.max_shift if max_shift is None else max_shift, int(ft.shape[-1])  # static under tracing
        padded = F.pad(fp, (d, d))
        return torch.cat(
            [(ft * padded[..., d - s : d - s + width]).mean(dim=1, keepdim=True) for s in range(-d, d + 1)], dim=1
        )

    def features(self, views: torch.Tensor) -> torch.Tensor:
        """(N, 2, H, Ws) sector views -> (N, K) pooled trunk features."""
        rows, half = self.input_shape[1], self.input_shape[2] // 2
        encoded = self.encoder(views.reshape(-1, 1, rows, half))  # (2N, C, H, Ws)
        pairs = encoded.reshape(-1, 2, encoded.shape[1], rows, half)  # sample-major: (t, t-1) of each view
        ft, fp = pairs[:, 0], pairs[:, 1]
        corr = self.correlation(ft, fp)  # (N, 2D+1, H, Ws)
        parts = [corr]
        image_t = views[:, :1]
        if self.range_channel:
            parts.append(image_t)
        if self.flow:
            sharpness = cast(torch.Tensor, self.sharpness)  # a Parameter whenever flow is on
            weights = torch.softmax(corr * sharpness, dim=1)
            shift = (weights * self.shifts.reshape(1, -1, 1, 1)).sum(dim=1, keepdim=True)  # columns
            metres = torch.exp(image_t * self.log_span) * self.r_min
            parts += [shift / self.max_shift, shift * metres / 10.0, self.sin_azimuth.expand_as(image_t)]
        z = torch.cat(parts, dim=1)
        coarse = self._coarse_correlation(ft, fp) if self.coarse else None
        for i, layer in enumerate(self.trunk):
            if i == self.coarse_at and coarse is not None:
                z = torch.cat([z, coarse], dim=1)
            z = layer(z)  # finally (N, 2 width, h, w)
        if self.pool == "mean":
            return z.mean(dim=(2, 3))
        if self.pool == "max":
            return z.amax(dim=(2, 3))
        return torch.cat([z.mean(dim=(2, 3)), z.amax(dim=(2, 3))], dim=1)

    def _coarse_correlation(self, ft: torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
        """The correlation of column-averaged features, at the trunk's resolution after its first pool."""
        k = (1, self.coarse)
        corr = self.correlation(F.avg_pool2d(ft, k, k), F.avg_pool2d(fp, k, k), self.coarse_shift)
        if self._coarse_rows > 1:
            corr = F.avg_pool2d(corr, (self._coarse_rows, 1), (self._coarse_rows, 1))
        # -1 and flatten keep the batch axis dynamic in an exported graph
        return corr.unsqueeze(-1).expand(-1, -1, -1, -1, self._coarse_repeat).flatten(3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head_forward(*self.pooled_features(x))

    def pooled_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 2, H, W) pairs -> the (B, K) pooled trunk features of the left and of the right sector view."""
        pooled = self.features(self.sector_views(x))  # (2B, K)
        left, right = pooled.reshape(2, -1, pooled.shape[1]).unbind(0)
        return left, right

    def head_forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """The head on pooled features (:meth:`pooled_features`): the network's outputs, as ``forward``.

        Split out so that the head can be refitted on features computed once
        (lidarodom.training.head_refit)."""
        out, hidden = run_head(self.head, torch.cat([left, right], dim=1))  # (B, 2), or (B, 4) shared sigma
        if not self.symmetric:
            return with_sigma(out, hidden, self.sigma_head)
        swapped, hidden_swapped = run_head(self.head, torch.cat([right, left], dim=1))
        # a mirror negates the yaw rate; speed and both sigmas stay
        sign = torch.tensor([1.0, -1.0, 1.0, 1.0][: out.shape[1]], dtype=out.dtype, device=out.device)
        out = 0.5 * (out + swapped * sign)
        if self.sigma_head is None:
            return out
        log_sigma = 0.5 * (self.sigma_head(hidden) + self.sigma_head(hidden_swapped))  # (B, 2) mirror-invariant
        return torch.cat([out, log_sigma], dim=1)


def grow_coarse(model: CorrNet, kwargs: dict, *, coarse: int = 6, coarse_shift: int = 12) -> tuple[CorrNet, dict]:
    """A copy of ``model`` (built with ``kwargs``) with a coarse correlation, computing the same outputs.

    Every weight is copied; the trunk convolution that the coarse channels join gets zero
    weights for them, so the grown network starts where ``model`` is and training grows the rest.
    """
    if model.coarse:
        raise ValueError("the network already has a coarse correlation")
    grown_kwargs = {**kwargs, "coarse": int(coarse), "coarse_shift": int(coarse_shift)}
    grown = CorrNet(**grown_kwargs)
    state = model.state_dict()
    target = grown.state_dict()
    for key, value in state.items():
        if target[key].shape == value.shape:
            target[key] = value.clone()
        else:  # the joined convolution: (out, in + extra, kh, kw); the extra inputs start at zero
            padded = torch.zeros_like(target[key])
            padded[:, : value.shape[1]] = value
            target[key] = padded
    grown.load_state_dict(target)
    return grown, grown_kwargs
