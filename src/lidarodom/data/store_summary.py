"""What ``Store.info()`` shows as a summary: the per-sequence table and the label ranges, as plain rows and text.

The command line renders them; nothing here prints.
"""

from __future__ import annotations

import math

from lidarodom.units import to_kmh

__all__ = ["info_table", "ranges_line"]


def info_table(info: dict) -> dict:
    """One row per sequence and the totals (:meth:`~lidarodom.data.store.Store.info`): a table's title,
    headers, rows (text), right-justified columns and total row."""
    title = f"{info['path']}  (store v{info['version']}, {info['image_dtype']} images, spec {info['spec'].get('name')})"
    numeric = ("frames", "pairs", "duration [s]", "distance [m]")
    rows = []
    for s in info["sequences"]:
        areas = ", ".join(f"{a}:{n}" for a, n in s["areas"].items()) or "-"
        row = (s["name"], s["role"] or "-", s.get("sensor") or "-", str(s["frames"]), str(s["pairs"]))
        rows.append((*row, f"{s['duration_s']:.1f}", f"{s['distance_m']:.1f}", s["label_source"] or "-", areas))
    total = (str(info["frames"]), str(info["pairs"]), f"{info['duration_s']:.1f}", f"{info['distance_m']:.1f}")
    headers = ("sequence", "role", "sensor", *numeric, "labels", "areas")
    return {
        "title": title,
        "headers": headers,
        "rows": rows,
        "right": numeric,
        "total": ("total", "", "", *total, "", ""),
    }


def ranges_line(info: dict) -> str | None:
    """The speed and yaw-rate ranges (km/h, deg/s) and the size on disk; None for a store without labels."""
    ranges = info["label_ranges"]
    if not ranges:
        return None
    v, w = ranges["speed_mps"], ranges["yaw_rate_rads"]
    return (
        f"speed {to_kmh(v[0]):.2f} … {to_kmh(v[1]):.2f} km/h · yaw rate "
        f"{math.degrees(w[0]):.2f} … {math.degrees(w[1]):.2f} deg/s · {info['size_bytes'] / 1e6:.1f} MB on disk"
    )
