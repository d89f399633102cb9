"""Small building blocks shared by the models."""

from __future__ import annotations

from typing import cast

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = [
    "SIGMA_FEATURES",
    "LocalResponseNorm",
    "SameConv2d",
    "SigmaHead",
    "bn_conv",
    "conv_same",
    "make_sigma_head",
    "n_outputs",
    "run_head",
    "wide_kernel_conv2d",
    "with_sigma",
]

# The outputs of every network, standardised (docs/conventions.md, "Outputs"): columns 0-1 are
# speed and yaw rate; a network built with ``sigma=True`` adds columns 2-3, the log of the
# standard deviation of each, in the same standardised units
# (clipped to lidarodom.inference.uncertainty.LOG_SIGMA_RANGE).
#
# Where the log sigmas come from (``sigma_features``):
# * "detached" (the default): a separate SigmaHead reads the estimate head's last hidden layer
#   through a stop-gradient, so nothing of the sigma head reaches the estimates: a network trained
#   with it gives the very estimates of the same network trained without it (same seed; the
#   trainer clips the two heads' gradients apart).  It is built last, so the weights before it are
#   initialised as without it.
# * "shared" (checkpoints from before the SigmaHead; lidarodom.models.checkpoint reads them so):
#   the estimate head's last layer has 4 outputs, and the shared trunk learns from both.
SIGMA_FEATURES = ("detached", "shared")


def n_outputs(sigma: bool, sigma_features: str = "detached") -> int:
    """Outputs of the estimate head's last layer: 4 for a "shared" sigma head, else 2."""
    return 4 if sigma and sigma_features == "shared" else 2


class SigmaHead(nn.Module):
    """The log standard deviations of (speed, yaw rate) from the estimate head's hidden features, detached."""

    def __init__(self, features: int, hidden: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(features, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 2))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features.detach())  # (B, F) -> (B, 2)


def make_sigma_head(sigma: bool, sigma_features: str, features: int) -> SigmaHead | None:
    """The SigmaHead of a network with a "detached" sigma head, else None (checks ``sigma_features``)."""
    if sigma_features not in SIGMA_FEATURES:
        raise ValueError(f"sigma_features must be one of {', '.join(SIGMA_FEATURES)}, got {sigma_features!r}")
    return SigmaHead(features) if sigma and sigma_features == "detached" else None


def run_head(head: nn.Sequential, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(head(z), hidden)``: a head ending in (dropout, linear), and the hidden layer that feeds them."""
    # the layers one by one: slicing a Sequential builds two new modules on every call (~30 us)
    layers = list(head)
    for layer in layers[:-2]:
        z = layer(z)
    hidden = z  # (B, F): the last hidden layer, before its dropout
    for layer in layers[-2:]:
        z = layer(z)
    return z, hidden


def with_sigma(out: torch.Tensor, hidden: torch.Tensor, sigma_head: SigmaHead | None) -> torch.Tensor:
    """(B, 2) estimates, or (B, 4) with the sigma head's log sigmas appended."""
    return out if sigma_head is None else torch.cat([out, sigma_head(hidden)], dim=1)


# oneDNN's direct (jit) fp32 weight-gradient kernels take kernels up to 13 (AVX2) or 14
# (AVX-512) columns wide; a 15-column kernel falls back to im2col + GEMM, 5-8x slower, and
# was 70 % of an fp32 training step (docs/training.md).  Wider kernels get their weight
# gradient in column slices of at most this width (benchmarks/bench_train.py sets
# SLICED_WEIGHT_GRAD = False to time oneDNN's own kernel).
_WEIGHT_GRAD_COLUMNS = 8
SLICED_WEIGHT_GRAD = True


class LocalResponseNorm(nn.Module):
    """Cross-channel LRN, numerically the same as :class:`torch.nn.LocalResponseNorm`.

    ``b_c = a_c / (k + alpha / size * sum_{c' in window(c)} a_c'^2) ** beta``.
    torch's module pads and average-pools a 5-D view, which is slow on CPU and breaks
    channels-last; the channel-window sum is a fixed banded 1x1 convolution here, a
    single matrix product that oneDNN runs fast in either memory format.
    """

    def __init__(self, size: int = 5, alpha: float = 1e-4, beta: float = 0.75, k: float = 2.0) -> None:
        super().__init__()
        self.size, self.alpha, self.beta, self.k = size, alpha, beta, k
        self._band: dict[tuple, torch.Tensor] = {}

    def band(self, channels: int, like: torch.Tensor) -> torch.Tensor:
        """(C, C, 1, 1) 0/1 matrix: output channel c sums input channels c - size//2 .. c + (size-1)//2."""
        key = (channels, like.device, like.dtype)
        if key not in self._band:
            c = torch.arange(channels)
            offset = c[None, :] - c[:, None]  # input minus output channel
            mask = (offset >= -(self.size // 2)) & (offset <= (self.size - 1) // 2)
            self._band[key] = mask.to(device=like.device, dtype=like.dtype)[:, :, None, None]
        return self._band[key]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        window = F.conv2d(x * x, self.band(x.shape[1], x))  # (B, C, H, W) sums of squares
        return x * (window * (self.alpha / self.size) + self.k).pow(-self.beta)

    def extra_repr(self) -> str:
        return f"size={self.size}, alpha={self.alpha}, beta={self.beta}, k={self.k}"


class SameConv2d(nn.Conv2d):
    """Stride-1 convolution with TensorFlow's 'same' padding: an even kernel pads one more at the end.

    torch's ``padding="same"`` does the same but warns about the copy it makes for
    even kernels; odd kernels use the convolution's own symmetric padding.
    """

    def __init__(self, c_in: int, c_out: int, kernel: tuple[int, int], *, bias: bool = True) -> None:
        kh, kw = kernel
        symmetric = (kh // 2 if kh % 2 else 0, kw // 2 if kw % 2 else 0)
        super().__init__(c_in, c_out, kernel, stride=1, padding=symmetric, bias=bias)
        # F.pad order: (left, right, top, bottom); only even kernels need explicit padding
        self.extra_pad = (*_even_pad(kw), *_even_pad(kh))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if any(self.extra_pad):
            x = F.pad(x, self.extra_pad)
        if SLICED_WEIGHT_GRAD and self.kernel_size[1] > _WEIGHT_GRAD_COLUMNS and _wants_sliced(x, self.weight):
            return wide_kernel_conv2d(x, self.weight, self.bias, cast(tuple[int, int], self.padding))  # set as a pair
        return super().forward(x)


def _wants_sliced(x: torch.Tensor, weight: torch.Tensor) -> bool:
    """fp32 training on CPU (where oneDNN picks the slow kernel); never while tracing or exporting."""
    return (
        weight.requires_grad
        and torch.is_grad_enabled()
        and x.device.type == "cpu"
        and x.dtype == torch.float32
        and not torch.is_autocast_enabled("cpu")
        and not torch.jit.is_tracing()
        and not torch.jit.is_scripting()
        and not torch.compiler.is_compiling()
    )


class _WideKernelConv(torch.autograd.Function):
    """A stride-1, undilated conv2d whose weight gradient is computed in column slices of the kernel.

    Forward and input gradient are oneDNN's own; the weight gradient of kernel columns
    [k0, k1) is the weight gradient of a (k1 - k0)-column convolution of the width-padded
    input shifted by k0, so the sum is the same (up to float summation order).
    """

    @staticmethod
    def forward(ctx, x, weight, bias, padding):
        ctx.save_for_backward(x, weight)
        ctx.padding, ctx.has_bias = padding, bias is not None
        return F.conv2d(x, weight, bias, padding=padding)

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        (ph, pw), needs = ctx.padding, ctx.needs_input_grad
        grad_x = grad_w = grad_b = None
        if needs[0]:
            grad_x = torch.ops.aten.convolution_backward(
                grad, x, weight, None, (1, 1), (ph, pw), (1, 1), False, (0, 0), 1, (True, False, False)
            )[0]
        if ctx.has_bias and needs[2]:  # apart: oneDNN would compute the weight gradient along with it
            grad_b = grad.sum((0, 2, 3))
        if needs[1]:
            cl = weight.is_contiguous(memory_format=torch.channels_last)
            fmt = torch.channels_last if cl else torch.contiguous_format
            xp = F.pad(x, (pw, pw))  # (B, C, H, W + 2 pw): the width padding made explicit
            out_w, kw, parts = grad.shape[-1], weight.shape[-1], []
            for k0 in range(0, kw, _WEIGHT_GRAD_COLUMNS):
                k1 = min(k0 + _WEIGHT_GRAD_COLUMNS, kw)
                xs = xp[..., k0 : k0 + out_w + k1 - k0 - 1].contiguous(memory_format=fmt)  # (B, C, H, W + k1-k0-1)
                ws = weight[..., k0:k1].contiguous(memory_format=fmt)  # only its shape and layout are used
                part = torch.ops.aten.convolution_backward(
                    grad, xs, ws, None, (1, 1), (ph, 0), (1, 1), False, (0, 0), 1, (False, True, False)
                )[1]
                parts.append(part)
            grad_w = torch.cat(parts, dim=-1).contiguous(memory_format=fmt)
        return grad_x, grad_w, grad_b, None


def wide_kernel_conv2d(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, padding: tuple[int, int]
) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, padding=padding)`` (stride 1) with the fast weight gradient of wide kernels."""
    return _WideKernelConv.apply(x, weight, bias, tuple(padding))


def _even_pad(k: int) -> tuple[int, int]:
    return ((k - 1) // 2, k // 2) if k % 2 == 0 else (0, 0)


def conv_same(c_in: int, c_out: int, kernel: tuple[int, int], *, bias: bool = True) -> nn.Conv2d:
    """Stride-1 'same' convolution (see :class:`SameConv2d`)."""
    return SameConv2d(c_in, c_out, kernel, bias=bias)


def bn_conv(c_in: int, c_out: int, kernel: tuple[int, int]) -> nn.Sequential:
    """'Same' convolution (no bias), BatchNorm, ReLU: the block of odonet and corrnet.

    A Sequential of exactly these three, so its weights are ``0.weight`` and ``1.*`` inside the
    network: the names every saved checkpoint of those networks carries.
    """
    # the convolution's bias is redundant before BatchNorm, which adds its own
    return nn.Sequential(conv_same(c_in, c_out, kernel, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))
