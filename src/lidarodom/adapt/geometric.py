"""Self-supervised geometric labels for ``adapt``: the point-to-plane loss of two consecutive scans.

Adapting the network to a vehicle without ground truth needs a signal that says how
wrong a predicted (speed, yaw rate) is: scan t-1, moved by the predicted planar motion,
should lie on the surfaces of scan t.  The work splits in two so that training stays cheap:

* :func:`~lidarodom.inference.registration.pair_geometry` (numpy, once per pair): the matches
  of scan t-1 to local planes of scan t at the refined motion, itself a pseudo-label;
* :func:`point_to_plane_loss` (torch, every step): the robust mean residual of those
  fixed matches at the network's (v, w), differentiable in both.
"""

from __future__ import annotations

import numpy as np

from lidarodom.inference.registration import (
    MIN_INLIER_FRACTION,
    MIN_MATCHES,
    PairGeometry,
    _residuals,
    pair_geometry,
    planar_motion,
    warp_points,
)

__all__ = [
    "MIN_INLIER_FRACTION",
    "MIN_MATCHES",
    "PairGeometry",
    "pair_geometry",
    "planar_motion",
    "point_to_plane_loss",
    "stack_geometries",
    "warp_points",
]


def stack_geometries(geometries: list[PairGeometry], *, max_points: int) -> dict:
    """Pad a batch of pairs to ``max_points`` each -> dict of torch tensors.

    Keys: ``points``, ``targets``, ``normals`` (B, max_points, 3) float32, ``mask``
    (B, max_points) bool (True = a real match), ``dt`` (B,) float32.  A pair with more
    matches keeps its first ``max_points`` (they are in random order, so that is a fair
    subsample).
    """
    import torch

    if max_points < 1:
        raise ValueError(f"max_points must be positive, got {max_points}")
    B = len(geometries)
    arrays = {key: np.zeros((B, max_points, 3), dtype=np.float32) for key in ("points", "targets", "normals")}
    mask = np.zeros((B, max_points), dtype=bool)
    for b, g in enumerate(geometries):
        m = min(len(g.points), max_points)
        for key in arrays:
            arrays[key][b, :m] = getattr(g, key)[:m]
        mask[b, :m] = True
    out = {key: torch.from_numpy(a) for key, a in arrays.items()}
    out["mask"] = torch.from_numpy(mask)
    out["dt"] = torch.tensor([g.dt for g in geometries], dtype=torch.float32)
    return out


def point_to_plane_loss(points, targets, normals, mask, speed, yaw_rate, dt, *, scale_m: float = 0.1):
    """Robust mean point-to-plane residual per pair at the predicted motion -> (B,) tensor.

    ``points``/``targets``/``normals`` (B, M, 3), ``mask`` (B, M) bool, ``speed`` [m/s] and
    ``yaw_rate`` [rad/s] (B,) (from the network: gradients flow into both), ``dt`` (B,) [s].
    Huber with threshold ``scale_m`` [m] (0.5 r^2 inside, linear outside, units m^2): convex
    in the residual, so the gradient points toward the minimum from any start, while a
    wrong match pulls with a bounded force.  A pair without any real match gives 0.
    """
    import torch

    _check_batch(torch, points, targets, normals, mask, speed, yaw_rate, dt)
    if not scale_m > 0:
        raise ValueError(f"scale_m must be positive, got {scale_m}")
    # Padding may hold anything, even NaN: zero it before use, as a NaN masked only afterwards
    # still turns the gradient into NaN.
    points, targets, normals = (
        torch.where(mask[..., None], a, torch.zeros_like(a)) for a in (points, targets, normals)
    )
    r = _residuals(torch, points, targets, normals, (speed * dt)[:, None], (yaw_rate * dt)[:, None])
    rho = torch.nn.functional.huber_loss(r, torch.zeros_like(r), reduction="none", delta=scale_m) * mask
    return rho.sum(dim=1) / mask.sum(dim=1).clamp(min=1).to(rho.dtype)


def _check_batch(torch, points, targets, normals, mask, speed, yaw_rate, dt) -> None:
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, M, 3), got {tuple(points.shape)}")
    B, M = points.shape[:2]
    for name, t in (("targets", targets), ("normals", normals)):
        if tuple(t.shape) != (B, M, 3):
            raise ValueError(f"{name}: expected shape {(B, M, 3)} like points, got {tuple(t.shape)}")
    if tuple(mask.shape) != (B, M) or mask.dtype != torch.bool:
        raise ValueError(f"mask: expected a bool tensor of shape {(B, M)}, got {mask.dtype} {tuple(mask.shape)}")
    for name, t in (("speed", speed), ("yaw_rate", yaw_rate), ("dt", dt)):
        if tuple(t.shape) != (B,):
            raise ValueError(f"{name}: expected shape {(B,)} (one per pair), got {tuple(t.shape)}")
