"""A PNG for people: the town map with the drives, and a bird's-eye view of one scan."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lidarodom.io_utils import save_figure
from lidarodom.sim.simulate import Simulation
from lidarodom.sim.world import World
from lidarodom.units import to_kmh

__all__ = ["write_preview"]


def _draw_map(ax, sim: Simulation, world: World) -> None:
    """The town's streets and building footprints, with the routes of its drives."""
    from matplotlib.collections import LineCollection, PolyCollection

    net = world.network
    ax.add_collection(
        PolyCollection([f for f in world.footprints], facecolors="0.75", edgecolors="0.6", linewidths=0.3)
    )
    segs = [net.xy[[a, b]] for a, b in net.edges]
    widths = [2 * hw * 0.35 for hw in net.edge_half_width]
    ax.add_collection(LineCollection(segs, colors="0.88", linewidths=widths, zorder=0))
    rb = [n for n, k in enumerate(net.node_kind) if k == "roundabout"]
    ax.scatter(net.xy[rb, 0], net.xy[rb, 1], s=40, facecolors="none", edgecolors="green", label="roundabout")
    colors = {"train": "tab:blue", "val": "tab:green", "test": "tab:orange"}
    for drive in sim.drives:
        if drive.scene != "town":
            continue  # a road of its own: not on the town's map
        st = drive.trajectory.sample(drive.frame_times)
        ax.plot(
            st["x"],
            st["y"],
            color=colors[drive.config.role],
            lw=1.2,
            label=f"seq {drive.config.sequence} ({drive.config.role}, {drive.distance_m / 1000:.1f} km)",
        )
        ax.plot(st["x"][0], st["y"][0], "o", color=colors[drive.config.role], ms=5)
    ax.axvline(net.x_split, color="k", ls=":", lw=0.8)
    for area, x in (("area A (train)", net.xy[:, 0].min()), ("area B (unseen)", net.x_split + 60)):
        ax.text(x, net.xy[:, 1].max() + 30, area, fontsize=10, weight="bold")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title(f"town (seed {sim.config.seed}, {world.n_triangles} triangles)")


def _draw_scan(ax, frame) -> Any:
    """Bird's-eye view of one scan, coloured by height; the scatter, for the colour bar."""
    pts = frame.points
    order = np.argsort(pts[:, 2])
    sc = ax.scatter(pts[order, 0], pts[order, 1], c=pts[order, 2], s=0.4, cmap="viridis", vmin=-1.9, vmax=3.0)
    ax.plot(0, 0, "r^", ms=6)
    ax.set_xlim(-40, 40)
    ax.set_ylim(-40, 40)
    ax.set_aspect("equal")
    ax.set_title(
        f"scan {frame.sequence}/{frame.index:06d} (area {frame.area}), {len(pts)} points; "
        f"{to_kmh(frame.speed):.0f} km/h, {np.degrees(frame.yaw_rate):+.0f} deg/s",
        fontsize=8,
    )
    ax.set_xlabel("x forward [m]")
    ax.set_ylabel("y left [m]")
    return sc


def write_preview(sim: Simulation, path: str | os.PathLike, frame_index: int | None = None) -> Path:
    """Map of the town with the routes + bird's-eye view of one scan of the first drive."""
    import matplotlib.pyplot as plt

    path = Path(path)
    drive = sim.drives[0]
    if frame_index is None:  # a frame under way, near the middle of the drive
        moving = np.flatnonzero(drive.trajectory.sample(drive.frame_times)["speed"] > 4.0)
        middle = drive.config.n_frames // 2
        frame_index = int(moving[np.argmin(np.abs(moving - middle))]) if moving.size else middle
    k = frame_index
    frame = sim.render(0, k)
    fig, (ax_map, ax_scan) = plt.subplots(1, 2, figsize=(16, 7), gridspec_kw={"width_ratios": [1.6, 1]})
    if sim.world is not None:
        _draw_map(ax_map, sim, sim.world)
    else:
        ax_map.set_axis_off()
    sc = _draw_scan(ax_scan, frame)
    fig.colorbar(sc, ax=ax_scan, label="z [m] (sensor frame)", shrink=0.8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
