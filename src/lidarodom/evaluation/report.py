"""The one-page report (Markdown and self-contained HTML) of an evaluation."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

from lidarodom.evaluation.sigma_coverage import CALIBRATION_HEADER, calibration_rows
from lidarodom.evaluation.table import area_label
from lidarodom.io_utils import atomic_path
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["headline_rows", "summary", "write_reports"]


# what a headline row's model is, where its key alone would not say
_HEADLINE_NAMES = {
    "filtered": "filtered (the network + the causal filter)",
    "smoothed": "smoothed (the network + the offline smoother, uses later scans)",
}


def headline_rows(metrics: dict) -> list[list[str]]:
    """Rows of the headline table: model, speed RMS, yaw-rate RMS, ms/frame (paper last)."""
    rows = []
    for name, m in metrics["models"].items():
        o = m["overall"]
        rows.append(
            [
                _HEADLINE_NAMES.get(name, name),
                f"{o['speed_kmh']['rms']:.2f}",
                f"{o['yaw_rate_degs']['rms']:.2f}",
                f"{m['ms_per_frame']:.2f}",
            ]
        )
    paper = metrics["paper_test_rms"]
    rows.append(["paper (its own test drive)", f"{paper['speed_kmh']:.2f}", f"{paper['yaw_rate_degs']:.2f}", "–"])
    return rows


def summary(metrics: dict) -> list:
    """What the evaluation shows in a terminal: where it was evaluated, the headline table (a dict of title,
    headers, rows, right) and, for a sigma head, how well its sigmas held (ideal 0.68 and 0.95)."""
    title = f"{metrics['n_transitions']} transitions of {', '.join(metrics['sequences'])}"
    headers = ("model", "speed RMS km/h", "yaw-rate RMS deg/s", "ms/frame")
    items: list = [f"evaluated on {metrics['evaluated_on']}"]
    items.append({"title": title, "headers": headers, "rows": headline_rows(metrics), "right": True})
    for key, label in (("speed_kmh", "speed"), ("yaw_rate_degs", "yaw rate")):
        if c := (metrics.get("calibration") or {}).get("overall", {}).get(key):
            items.append(
                f"sigma of the {label}: {c['within_1sigma']:.0%} of errors within 1σ, {c['within_2sigma']:.0%} "
                f"within 2σ (ideal 68 %, 95 %); corr(σ, |error|) {c['sigma_error_corr']:+.2f}"
            )
    return items


def _area_rows(metrics: dict) -> list[list[str]]:
    """Per area, each tag with the scene it names (``H (highway)``), ``(unseen)`` where no training drive went."""
    unseen = set(metrics.get("unseen_areas", []))
    rows = _group_rows(metrics, "per_area")
    for row in rows:
        row[1] = area_label(row[1]) + (" (unseen)" if row[1] in unseen else "")
    return rows


def _fmt(value, spec: str) -> str:
    return "–" if value is None or not math.isfinite(value) else format(value, spec)


def _speed_bin_rows(metrics: dict) -> list[list[str]]:
    """Per model and bin of true speed: n, then RMS, bias and 1σ/2σ coverage of speed and of yaw rate."""
    rows = []
    for model, m in metrics["models"].items():
        for key, b in m.get("per_speed_bin", {}).items():
            row = [model, key, str(b["n"])]
            for out in ("speed_kmh", "yaw_rate_degs"):
                s = b[out]
                row += [_fmt(s["rms"], ".2f"), _fmt(s["bias"], "+.2f")]
                row += [_fmt(s.get("within_1sigma"), ".2f"), _fmt(s.get("within_2sigma"), ".2f")]
            rows.append(row)
    return rows


def _group_rows(metrics: dict, group: str) -> list[list[str]]:
    rows = []
    for model, m in metrics["models"].items():
        for key, stats in m[group].items():
            s, w = stats["speed_kmh"], stats["yaw_rate_degs"]
            rows.append(
                [
                    model,
                    key,
                    str(s["n"]),
                    f"{s['rms']:.2f}",
                    f"{s['mae']:.2f}",
                    f"{s['bias']:+.2f}",
                    f"{s['p95']:.2f}",
                    f"{s['max']:.2f}",
                    f"{w['rms']:.2f}",
                    f"{w['mae']:.2f}",
                    f"{w['bias']:+.2f}",
                    f"{w['p95']:.2f}",
                    f"{w['max']:.2f}",
                ]
            )
    return rows


def _drift_rows(metrics: dict) -> list[list[str]]:
    rows = []
    for seq, models in metrics["trajectory"].items():
        for model, d in models.items():
            rows.append(
                [
                    seq,
                    model,
                    f"{d['distance_m']:.0f}",
                    f"{d['endpoint_error_m']:.1f}",
                    f"{d['endpoint_error_pct']:.1f}",
                    f"{d['drift']['translation_pct']:.2f}",
                    f"{d['drift']['rotation_deg_per_100m']:.2f}",
                ]
            )
    return rows


def _lag_rows(metrics: dict) -> list[list[str]]:
    rows = []
    for model, lag in metrics.get("lag", {}).items():
        speed, yaw = lag["speed"], lag["yaw_rate"]
        if not speed["n"]:
            continue
        rows.append(
            [
                model,
                str(speed["n"]),
                f"{1e3 * speed['lag_s']:+.0f}",
                f"{speed['rms'] * MPS_TO_KMH:.2f} → {speed['rms_at_lag'] * MPS_TO_KMH:.2f}",
                f"{1e3 * yaw['lag_s']:+.0f}",
                f"{yaw['rms'] * RADS_TO_DEGS:.2f} → {yaw['rms_at_lag'] * RADS_TO_DEGS:.2f}",
            ]
        )
    return rows


def _quality_rows(quality: dict | None) -> list[list[str]]:
    if not quality:
        return []
    keys = ("valid_share", "median_quality", "speed_kmh_rms_valid", "yaw_rate_degs_rms_valid")
    return [[f"{quality[k]:.3f}" if k in keys[:2] else f"{quality[k]:.2f}" for k in keys]]


_GROUP_HEADER = [
    "model",
    "group",
    "n",
    "speed RMS",
    "MAE",
    "bias",
    "p95",
    "max",
    "yaw RMS",
    "MAE",
    "bias",
    "p95",
    "max",
]
_SPEED_BIN_HEADER = [
    "model",
    "bin",
    "n",
    "speed RMS km/h",
    "bias",
    "within 1σ",
    "2σ",
    "yaw RMS deg/s",
    "bias",
    "within 1σ",
    "2σ",
]
_SECTIONS = (
    ("Headline (km/h, deg/s)", ["model", "speed RMS km/h", "yaw-rate RMS deg/s", "ms/frame"], headline_rows),
    ("Per sequence (speed km/h, yaw rate deg/s)", _GROUP_HEADER, lambda m: _group_rows(m, "per_sequence")),
    ("Per area (unseen: no training sequence of the store visits it)", _GROUP_HEADER, _area_rows),
    ("Per true-speed band", _GROUP_HEADER, lambda m: _group_rows(m, "per_speed_band")),
    (
        "Per speed bin (true speed; σ coverage of the network's own sigma, ideal 0.68 and 0.95)",
        _SPEED_BIN_HEADER,
        _speed_bin_rows,
    ),
    (
        "Dead-reckoned trajectory (drift over 100–800 m segments, KITTI-style)",
        ["sequence", "model", "distance m", "end-point error m", "end-point %", "translation %", "rotation deg/100 m"],
        _drift_rows,
    ),
    (
        "Lag behind the truth (the time shift of the truth that fits each model best; positive: late)",
        [
            "model",
            "rows",
            "speed lag ms",
            "speed RMS km/h, as is → at that lag",
            "yaw-rate lag ms",
            "yaw RMS deg/s → at lag",
        ],
        _lag_rows,
    ),
    (
        "Quality and the valid flag (docs/realtime.md: invalid = quality < 0.5)",
        ["valid share", "median quality", "speed RMS of the valid km/h", "yaw RMS of the valid deg/s"],
        lambda m: _quality_rows(m.get("quality")),
    ),
    (
        "Calibration of the network's sigma (ideal: 0.68 within 1σ, 0.95 within 2σ)",
        CALIBRATION_HEADER,
        calibration_rows,
    ),
)


def _markdown(metrics: dict, plots: list[tuple[str, str]]) -> str:
    lines = [
        f"# Evaluation of {metrics['model']} ({metrics['checkpoint']})",
        "",
        f"Data: `{metrics['data']}` — {metrics['n_transitions']} transitions in "
        f"{len(metrics['sequences'])} sequence(s); image spec `{metrics['spec']}`.",
        "",
    ]
    for title, header, rows_of in _SECTIONS:
        if not rows_of(metrics):
            continue
        lines += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows_of(metrics)] + [""]
    lines += ["## Figures", ""] + [f"![{caption}]({file})\n\n*{caption}*\n" for caption, file in plots]
    return "\n".join(lines)


def _html(metrics: dict, plots: list[tuple[str, str]], out: Path) -> str:
    parts = [
        f"<h1>Evaluation of {html.escape(metrics['model'])}</h1>",
        f"<p>Checkpoint <code>{html.escape(metrics['checkpoint'])}</code>; data <code>{html.escape(metrics['data'])}"
        f"</code>: {metrics['n_transitions']} transitions; spec <code>{html.escape(metrics['spec'])}</code>.</p>",
    ]
    for title, header, rows_of in _SECTIONS:
        if not rows_of(metrics):
            continue
        head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows_of(metrics))
        parts.append(f"<h2>{html.escape(title)}</h2><table><tr>{head}</tr>{body}</table>")
    for caption, file in plots:  # embedded, so the page reads offline and alone
        data = base64.b64encode((out / file).read_bytes()).decode()
        parts.append(
            f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;font-size:12px}"
        "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}img{max-width:100%}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>lidarodom evaluation</title>"
        f"<style>{style}</style></head><body>{''.join(parts)}</body></html>"
    )


def write_reports(out: Path, metrics: dict, plots: list[tuple[str, str]]) -> None:
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(_markdown(metrics, plots))
    with atomic_path(out / "report.html") as tmp:
        tmp.write_text(_html(metrics, plots, out))
