"""Small building blocks shared by the models."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["LocalResponseNorm", "SameConv2d", "conv_same"]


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
        symmetric = tuple(k // 2 if k % 2 else 0 for k in kernel)
        super().__init__(c_in, c_out, kernel, stride=1, padding=symmetric, bias=bias)
        # F.pad order: (left, right, top, bottom); only even kernels need explicit padding
        self.extra_pad = (*_even_pad(kw), *_even_pad(kh))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if any(self.extra_pad):
            x = F.pad(x, self.extra_pad)
        return super().forward(x)


def _even_pad(k: int) -> tuple[int, int]:
    return ((k - 1) // 2, k // 2) if k % 2 == 0 else (0, 0)


def conv_same(c_in: int, c_out: int, kernel: tuple[int, int], *, bias: bool = True) -> nn.Conv2d:
    """Stride-1 'same' convolution (see :class:`SameConv2d`)."""
    return SameConv2d(c_in, c_out, kernel, bias=bias)
