"""Figures: the data image as the paper's Figure 4 shows it.

The plotting functions return matplotlib figures; :func:`write_image_files` saves one
(atomically, see :func:`lidarodom.io_utils.save_figure`) with the image array beside it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from lidarodom.image import PAPER_SPEC, ImageSpec

__all__ = ["image_line", "plot_data_image", "write_image_files"]


def _azimuth_ticks(spec: ImageSpec, every_deg: float = 30.0) -> tuple[list[float], list[str]]:
    """Column positions and labels of round azimuths inside each sector."""
    positions, labels = [], []
    offset = 0
    for (start, stop), n in zip(spec.sectors_deg, spec.sector_columns):
        first = np.ceil(start / every_deg) * every_deg
        for az in np.arange(first, stop + 1e-9, every_deg):
            positions.append(offset + (az - start) / spec.column_width_deg - 0.5)
            labels.append(f"{az:.0f}°")
        offset += n
    return positions, labels


def _draw_one(ax, image: np.ndarray, spec: ImageSpec, title: str, cmap: str):
    im = ax.imshow(image, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto", interpolation="nearest")
    offset = 0
    for n in spec.sector_columns[:-1]:
        offset += n
        ax.axvline(offset - 0.5, color="white", lw=1.5)  # sector boundary
    positions, labels = _azimuth_ticks(spec)
    secondary = ax.secondary_xaxis("top")
    secondary.set_xticks(positions, labels, fontsize=7)
    secondary.set_xlabel("azimuth (0° = forward, 90° = left)", fontsize=8)
    ax.set_xlabel("column")
    rows = np.arange(spec.n_rows)
    ax.set_yticks(rows, [f"{i}  ({e:+.0f}°)" for i, e in zip(rows, spec.row_centres_deg())], fontsize=7)
    ax.set_ylabel("row (elevation)")
    ax.set_title(title, fontsize=9, loc="left")
    return im


def plot_data_image(
    image: np.ndarray,
    *,
    spec: ImageSpec = PAPER_SPEC,
    title: str = "data image",
    previous: np.ndarray | None = None,
    cmap: str = "viridis",
) -> Figure:
    """Render a data image (H, W) — and optionally the one at t-1 below it — like Figure 4.

    Both sectors side by side (left sector, then right), rows labelled with
    their elevation, columns with their index and azimuth, and a colour bar
    of the normalised log range.
    """
    img = np.asarray(image)
    if img.shape != spec.shape:
        raise ValueError(f"image: expected shape {spec.shape} for spec {spec.name!r}, got {img.shape}")
    panels = [(img, title)] + ([(np.asarray(previous), "t − 1")] if previous is not None else [])
    height = max(2.2, 0.25 * spec.n_rows + 1.6)
    fig, axes = plt.subplots(len(panels), 1, figsize=(12, height * len(panels)), squeeze=False, layout="constrained")
    for ax, (panel, panel_title) in zip(axes[:, 0], panels):
        im = _draw_one(ax, panel, spec, panel_title, cmap)
    cbar = fig.colorbar(im, ax=axes[:, 0].tolist(), fraction=0.03, pad=0.01)
    r_ticks = [r for r in (1, 2, 5, 10, 20, 50, 100, 200) if spec.r_min <= r <= spec.r_max]
    # Ticks at round ranges make the log scale readable; the bar itself is the 0-1 value.
    cbar.set_ticks(spec.normalise(np.array(r_ticks)), labels=[f"{r} m" for r in r_ticks], fontsize=7)
    cbar.set_label("range (log-normalised to 0–1)", fontsize=8)
    return fig


def image_line(out, points, image, spec) -> str:
    """What ``lidarodom image`` wrote: the points, the image's size and spec, its share of near pixels, its values."""
    filled = float((image < 1.0).mean())
    return (
        f"wrote {out}  ·  {points.shape[0]:,} points → image {image.shape[0]}×{image.shape[1]} "
        f"(spec {spec.name}), {filled:.0%} of pixels nearer than r_max, values {image.min():.3f}…{image.max():.3f}"
    )


def write_image_files(fig: Figure, out: Path, image: np.ndarray, npy: Path | None = None) -> None:
    """The figure to ``out`` and, with ``npy``, the image array (float32) as .npy; a failure leaves neither
    and raises ``ValueError`` naming the file it could not write."""
    from lidarodom.io_utils import atomic_path, save_figure

    written: list[Path] = []
    try:
        written.append(save_figure(fig, out))
        if npy:
            with atomic_path(npy, suffix=".npy") as tmp:
                np.save(tmp, image)
    except (OSError, ValueError) as exc:
        for path in written:
            path.unlink(missing_ok=True)
        raise ValueError(f"could not write {npy if written else out}: {exc}") from None
