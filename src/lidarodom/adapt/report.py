"""``RUN/adapt_report.md``, ``RUN/adapt_metrics.json`` and ``RUN/plots/``: what an adaptation did."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lidarodom.adapt.config import AdaptConfig
from lidarodom.io_utils import atomic_write_text, save_figure

__all__ = ["summary_lines", "write_report"]


def _cell(values) -> str:
    a, b = values
    return "—" if not (np.isfinite(a) and np.isfinite(b)) else f"{a:.2f} / {b:.2f}"


def _plot_name(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in label).strip("_")[-80:] + ".png"


def _plot(series: dict, path: Path, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lidarodom.units import SI_TO_REPORT

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    t = series["t"] - (series["t"][0] if len(series["t"]) else 0.0)
    for k, (ax, unit) in enumerate(zip(axes, ("speed [km/h]", "yaw rate [deg/s]"))):
        ax.plot(t, series["teacher"][:, k] * SI_TO_REPORT[k], "k.", ms=3, label="teacher (KISS-ICP)")
        ax.plot(t, series["before"][:, k] * SI_TO_REPORT[k], color="tab:red", lw=1, label="zero-shot")
        ax.plot(t, series["after"][:, k] * SI_TO_REPORT[k], color="tab:blue", lw=1, label="adapted")
        if series["holdout"].any():
            ax.axvspan(t[series["holdout"]].min(), t[series["holdout"]].max(), color="0.9", label="held out")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(label, fontsize=9)
    axes[1].set_xlabel("time [s]")
    save_figure(fig, path)
    plt.close(fig)


def _recording_rows(result) -> list[str]:
    lines = [
        "| recording | scans | usable pairs | dropped (why) | zero-shot: held out / all | adapted: held out / all |",
        "|---|---:|---:|---|---|---|",
    ]
    for r in result.recordings:
        dropped = ", ".join(f"{n} {why}" for why, n in sorted(r.dropped.items(), key=lambda kv: -kv[1])) or "none"
        lines.append(
            f"| `{r.label}` | {r.scans} (+{r.skipped} unreadable) | {r.usable_pairs} | {dropped} | "
            f"{_cell(r.before['holdout'])} · {_cell(r.before['all'])} | {_cell(r.after['holdout'])} · "
            f"{_cell(r.after['all'])} |"
        )
    return lines


def _candidate_rows(result) -> list[str]:
    lines = ["| candidate | anchor | held-out score | simulated score | eligible |", "|---:|---:|---:|---:|---|"]
    for row in result.candidates:
        mark = " **(kept)**" if row.index == result.chosen_candidate else ""
        lines.append(
            f"| {row.index}{mark} | {row.anchor:g} | {row.holdout_score:.4f} | {row.sim_score:.4f} | "
            f"{'yes' if row.eligible else 'no'} |"
        )
    return lines


def write_report(result, cfg: AdaptConfig) -> Path:
    """The report, the metrics (JSON) and one plot per recording, each written atomically."""
    from lidarodom.adapt.run_folder import MIN_CALIBRATION_PAIRS

    run_dir = Path(result.run_dir)
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    for label, series in result.series.items():
        _plot(series, plots / _plot_name(label), label)
    c = result.calibration
    lines = [
        "# Adaptation report",
        "",
        f"Adapted from `{result.init}` to the scans of "
        f"{len(result.recordings)} sequence(s) of a `{result.sensor}` in {result.seconds:.0f} s ("
        + ", ".join(f"{name} {s:.0f} s" for name, s in result.timings.items())
        + ").",
        "",
        "**Ground truth was never read.** Every recording was opened scans only (`truth=False`): its poses, "
        "IMU and ground-truth files were not opened, even where it has them. The labels are the KISS-ICP "
        "teacher's, run forward and backward over the scans.",
        "",
        "## Per recording: agreement with the teacher",
        "",
        "RMS of the student against the teacher over the one-scan pairs, speed km/h / yaw rate deg/s: on the "
        f"held-out last {cfg.holdout_fraction:.0%} of each recording's time (never trained on), and on all kept pairs.",
        "",
        *_recording_rows(result),
        "",
        "Plots: " + ", ".join(f"`plots/{_plot_name(label)}`" for label in result.series),
        "",
        "## Sigma",
        "",
        (
            f"Factors {result.sigma_scale[0]:.3f} (speed) and {result.sigma_scale[1]:.3f} (yaw rate), fitted on "
            f"{c['pairs']} held-out pairs with the teacher's own noise added in. Within 1σ: "
            if c["fitted"]
            else f"Too few held-out pairs to fit the factors ({c['pairs']}; at least {MIN_CALIBRATION_PAIRS} "
            "are needed): "
            f"the initial model's are kept, {result.sigma_scale[0]:.3f} / {result.sigma_scale[1]:.3f}. Within 1σ: "
        )
        + f"{c['within_1sigma'][0]:.0%} / {c['within_1sigma'][1]:.0%}; within 2σ: {c['within_2sigma'][0]:.0%} / "
        f"{c['within_2sigma'][1]:.0%} (speed / yaw rate, on the pairs they were fitted on).",
        "",
        "## The fit",
        "",
        f"Pairs: {result.pairs['train']} trained on (and their mirror images), {result.pairs['holdout']} held out, "
        f"{result.pairs['rehearsal']} simulated pairs rehearsed, {result.pairs['sim_val']} simulated validation "
        "pairs. The head's last layer is refitted in closed form for each anchor (its pull toward the initial "
        "weights; candidate 0 is the initial layer). The candidate kept is the best on the held-out tails among "
        f"those whose simulated score is at most {1 + cfg.sim_tolerance:.2f} x the initial model's.",
        "",
        *_candidate_rows(result),
        "",
    ]
    path = atomic_write_text(run_dir / "adapt_report.md", "\n".join(lines))
    metrics = {
        "recordings": [r.__dict__ for r in result.recordings],
        "candidates": [e.__dict__ for e in result.candidates],
        "chosen_candidate": result.chosen_candidate,
        "sigma_scale": list(result.sigma_scale),
        "calibration": c,
        "pairs": result.pairs,
        "seconds": result.seconds,
        "timings": result.timings,
        "sensor": result.sensor,
        "poses_read": False,
    }
    atomic_write_text(run_dir / "adapt_metrics.json", json.dumps(metrics, indent=1, default=float) + "\n")
    return path


def summary_lines(result) -> list[str]:
    """What an adaptation (an :class:`~lidarodom.adapt.run.AdaptResult`) did, one line per recording and one
    for the candidate kept and the files written."""
    lines = [
        f"{r.label}: {r.usable_pairs} pairs; against the teacher (held out) "
        f"{r.before['holdout'][0]:.2f} -> {r.after['holdout'][0]:.2f} km/h, "
        f"{r.before['holdout'][1]:.2f} -> {r.after['holdout'][1]:.2f} deg/s"
        for r in result.recordings
    ]
    written = f"{result.checkpoint} and {result.run_dir / 'adapt_report.md'} ({result.seconds:.0f} s)"
    return [*lines, f"candidate kept: {result.chosen_candidate} (0: the initial layer); written: {written}"]
