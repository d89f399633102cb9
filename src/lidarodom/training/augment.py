"""Training augmentations of a batch of pairs: each keeps the label consistent with the images."""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from lidarodom.image import ImageSpec, make_image
from lidarodom.sensors import get_sensor
from lidarodom.training.config import DataConfig

__all__ = [
    "add_open_land",
    "add_rotation",
    "add_stops",
    "augment_batch",
    "open_ground_row_values",
    "reverse_time",
    "scale_world",
    "shift_columns",
]


def augment_batch(
    x: torch.Tensor, y: torch.Tensor, periods: np.ndarray, cfg: DataConfig, rng: np.random.Generator, spec: ImageSpec
) -> None:
    """All configured augmentations of a training batch, in place: x (B, 2, H, W), y (B, 2) SI.

    Order matters: reversal and standstills first, so that the extra yaw of
    :func:`add_rotation` also lands on them (a standstill plus a rotation is a turn
    on the spot); open land before the rotation, so that its edges turn with the
    scene; the sector roll last, as it moves both scans alike.
    """
    if cfg.reverse_prob:
        reverse_time(x, y, prob=cfg.reverse_prob, rng=rng)
    if cfg.stop_prob:
        add_stops(x, y, prob=cfg.stop_prob, noise=cfg.stop_noise, rng=rng)
    if cfg.scale_prob:
        scale_world(x, y, prob=cfg.scale_prob, scale_range=cfg.scale_range, rng=rng, spec=spec)
    if cfg.open_land_prob:
        add_open_land(
            x,
            prob=cfg.open_land_prob,
            share=cfg.open_land_share,
            rng=rng,
            ground=open_ground_row_values(spec, sensor=cfg.open_land_sensor),
        )
    if cfg.rotation_columns:
        add_rotation(
            x,
            y,
            periods,
            max_columns=cfg.rotation_columns,
            prob=cfg.rotation_prob,
            rng=rng,
            sectors=spec.sector_columns,
            column_width_deg=spec.column_width_deg,
        )
    if cfg.column_shift:
        x[:] = shift_columns(x, cfg.column_shift, rng, spec.sector_columns)


def shift_columns(x: torch.Tensor, max_shift: int, rng: np.random.Generator, sectors: tuple[int, ...]) -> torch.Tensor:
    """Roll each azimuth sector of the whole batch by one random k in [-max_shift, max_shift] columns.

    A small roll mimics a slightly different sensor yaw mounting; both scans of a
    pair move together, so the motion between them, and the label, are unchanged.
    """
    k = int(rng.integers(-max_shift, max_shift + 1)) if max_shift else 0
    if k == 0:
        return x
    parts, start = [], 0
    for n in sectors:
        parts.append(torch.roll(x[..., start : start + n], shifts=k, dims=-1))
        start += n
    return torch.cat(parts, dim=-1)


def add_rotation(
    x: torch.Tensor,
    y: torch.Tensor,
    dt: np.ndarray,
    *,
    max_columns: int,
    prob: float,
    rng: np.random.Generator,
    sectors: tuple[int, ...],
    column_width_deg: float,
) -> None:
    """Synthesise extra yaw: shift the image at t of some pairs by k whole columns (in place).

    A left turn by an extra angle d_psi between the scans moves every static point's
    azimuth by -d_psi, i.e. the content of the image at t moves d_psi / column width
    columns towards lower column numbers in both sectors (checked on simulated turns),
    while the translation part of the motion is unchanged.  So ``x_t[c] <- x_t[c + k]``
    with label ``yaw_rate += k * column width / dt`` is a valid pair of another motion:
    turns at speeds the drive never turned at (a single drive ties sharp turns to
    corner speeds).  Whole columns copy pixels exactly (no interpolation blur for the
    network to spot); the k columns that enter at a sector edge repeat the edge column.
    ``x`` (B, 2, H, W), ``y`` (B, 2) SI, ``dt`` (B,) seconds.
    """
    batch = x.shape[0]
    k = rng.integers(1, max_columns + 1, batch) * rng.choice([-1, 1], batch) * (rng.random(batch) < prob)
    if not k.any():
        return
    start = 0
    for n in sectors:
        src = np.clip(np.arange(n)[None, :] + k[:, None], 0, n - 1)  # (B, n) source column of each column
        index = torch.from_numpy(src + start)[:, None, :].expand(-1, x.shape[2], -1)  # (B, H, n)
        x[:, 0, :, start : start + n] = torch.gather(x[:, 0], 2, index)
        start += n
    y[:, 1] += torch.from_numpy(k * math.radians(column_width_deg) / dt).float()


def add_stops(x: torch.Tensor, y: torch.Tensor, *, prob: float, noise: float, rng: np.random.Generator) -> None:
    """Turn some pairs into a standstill: the image at t-1 becomes the image at t, label (0, 0) (in place).

    A single drive stops only in a few places, so the network can learn "this
    street looks like 20 km/h" instead of "nothing moved"; a stop anywhere teaches
    the latter.  Followed by :func:`add_rotation` it gives turns on the spot.  A
    little noise on the copy stands in for the scan-to-scan range noise of a real stop.
    """
    chosen = np.flatnonzero(rng.random(x.shape[0]) < prob)
    if not len(chosen):
        return
    idx = torch.from_numpy(chosen)
    copy = x[idx, 0]  # (k, H, W)
    if noise:
        copy = (copy + noise * torch.from_numpy(rng.standard_normal(copy.shape).astype(np.float32))).clamp(0, 1)
    x[idx, 1] = copy
    y[idx] = 0.0


def scale_world(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    prob: float,
    scale_range: tuple[float, float],
    rng: np.random.Generator,
    spec: ImageSpec,
) -> None:
    """Put some pairs in a world scaled by s: every range times s, the speed times s (in place).

    A street s times wider, driven s times faster, gives the same pictures at s times
    the range; the yaw rate is unchanged.  With the log normalisation a range factor is
    a shift of ln(s) / ln(r_max / r_min) of every return, the same in both scans;
    pixels without a return stay so.  One drive's streets have a few typical widths, so
    without this the network can tie the speed to how far the facades are — which is
    what failed in the unseen area.  (The road below the sensor scales too, so the ground
    rows are only approximately right; measured to help anyway: docs/training.md.)
    """
    batch = x.shape[0]
    chosen = np.flatnonzero(rng.random(batch) < prob)
    if not len(chosen):
        return
    lo, hi = np.log(scale_range[0]), np.log(scale_range[1])
    s = np.exp(rng.uniform(lo, hi, len(chosen)))
    idx = torch.from_numpy(chosen)
    shift = torch.from_numpy(np.log(s) / math.log(spec.r_max / spec.r_min)).float()[:, None, None, None]
    sub = x[idx]  # (k, 2, H, W)
    x[idx] = torch.where(sub < 1.0, (sub + shift).clamp(0.0, 1.0), sub)
    y[idx, 0] *= torch.from_numpy(s).float()


def reverse_time(x: torch.Tensor, y: torch.Tensor, *, prob: float, rng: np.random.Generator) -> None:
    """Swap the two scans of some pairs: the same street driven backwards (in place).

    Played backwards, the vehicle moves at the same speed and turns the other way, so
    the label becomes (speed, -yaw rate).  The flow of the scene reverses while the
    places stay, which keeps the network from reading the speed off the look of a street.
    """
    chosen = torch.from_numpy(np.flatnonzero(rng.random(x.shape[0]) < prob))
    if len(chosen):
        x[chosen] = x[chosen].flip(1)  # (k, 2, H, W): channel 0 <-> channel 1
        y[chosen, 1] *= -1


@functools.lru_cache(maxsize=8)  # called for every training batch; the answer depends on the spec alone
def open_ground_row_values(spec: ImageSpec, *, sensor: str) -> np.ndarray:
    """(H,) image value of each row when ``sensor`` sees nothing but flat, empty ground.

    Made by imaging a synthetic scan of the sensor's beams hitting a flat road
    from its mount height, so each row holds what the image builder would give
    (the nearest beam of the bin), and rows above the horizon hold r_max.
    """
    model = get_sensor(sensor)
    azimuth = np.radians(np.arange(0.0, 360.0, model.azimuth_resolution_deg))  # (A,)
    elevation = np.radians(np.array(model.beam_elevations_deg))
    elevation = elevation[elevation < 0][:, None]  # (B, 1): beams that hit the ground
    ranges = np.minimum(model.mount_height_m / np.sin(-elevation), spec.r_max)  # (B, 1)
    horizontal = ranges * np.cos(elevation)
    points = np.stack(
        np.broadcast_arrays(horizontal * np.cos(azimuth), horizontal * np.sin(azimuth), -ranges * np.sin(-elevation)),
        axis=-1,
    ).reshape(-1, 3)  # (B*A, 3)
    return np.median(make_image(points, spec=spec), axis=1).astype(np.float32)


def add_open_land(
    x: torch.Tensor, *, prob: float, share: tuple[float, float], rng: np.random.Generator, ground: np.ndarray
) -> None:
    """Clear a block of columns of some pairs to empty flat ground, in both scans alike (in place).

    Flat open ground looks the same from anywhere, so a cleared block carries no
    motion and the label stays: the rest of the scene must tell the speed.  One
    drive in a dense town never shows a scene with structure on one side only or
    sparse (a link road through fields, a parking lot), and the network trained on it
    read those scenes as slow; this shows it such scenes.  ``x`` (B, 2, H, W),
    ``ground`` (H,) row values from :func:`open_ground_row_values`.
    """
    batch, width = x.shape[0], x.shape[-1]
    chosen = np.flatnonzero(rng.random(batch) < prob)
    if not len(chosen):
        return
    n_cols = np.round(rng.uniform(share[0], share[1], len(chosen)) * width).astype(int)
    starts = rng.integers(0, width - n_cols + 1)
    column = torch.from_numpy(ground)[:, None]  # (H, 1), broadcast over the block's columns
    for i, c0, n in zip(chosen, starts, n_cols):
        x[i, :, :, c0 : c0 + n] = column
