"""The adapt run folder: what it may hold, when a rerun continues, and the refusals of short recordings."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from lidarodom.adapt.config import MIN_RECORDING_PAIRS, MIN_TOTAL_PAIRS, AdaptConfig, AdaptError
from lidarodom.adapt.pairs import PairSet
from lidarodom.adapt.recordings import RecordingData
from lidarodom.io_utils import atomic_path

__all__ = ["CONFIG_FILE", "MIN_CALIBRATION_PAIRS", "RUN_FILES", "prepare_run", "refuse_short"]

CONFIG_FILE = "adapt_config.json"
#: The fewest held-out pairs the sigma factors are fitted on (below: the initial model's are kept).
MIN_CALIBRATION_PAIRS = 30
RUN_FILES = {CONFIG_FILE, "cache", "rehearsal.store", "best.pt", "adapt_report.md", "adapt_metrics.json", "plots"}


def prepare_run(run_dir: Path, cfg: AdaptConfig, recordings: list[str], init: str, force: bool) -> None:
    """A new or empty folder, or this same adaptation killed before its end (continued from its cache)."""
    record = {"recordings": [str(Path(r).resolve()) for r in recordings], "init": str(init), **cfg.model_dump()}
    if run_dir.exists() and not run_dir.is_dir():
        raise AdaptError(f"--out {run_dir}: is a file, not a folder; choose a new run folder")
    if run_dir.is_dir() and not force:
        names = sorted(p.name for p in run_dir.iterdir() if not p.name.startswith("."))
        foreign = [n for n in names if n not in RUN_FILES]
        if foreign:
            raise AdaptError(
                f"--out {run_dir}: not an adapt run folder (it holds {', '.join(foreign[:4])}); "
                "choose a new folder, or pass --force"
            )
        if (run_dir / "best.pt").is_file():
            raise AdaptError(
                f"--out {run_dir}: already holds a finished adaptation (best.pt); choose another "
                "folder, or pass --force to redo it"
            )
        if names and (run_dir / CONFIG_FILE).is_file():
            previous = json.loads((run_dir / CONFIG_FILE).read_text())
            if previous != record:
                raise AdaptError(
                    f"--out {run_dir}: holds an unfinished adaptation with other recordings or "
                    "settings; pass the same ones to continue it, or --force to start again"
                )
    run_dir.mkdir(parents=True, exist_ok=True)
    if force:
        for name in ("best.pt", "adapt_report.md", "adapt_metrics.json"):
            (run_dir / name).unlink(missing_ok=True)
    with atomic_path(run_dir / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")


def refuse_short(datas: list[RecordingData], pairs: PairSet) -> None:
    """AdaptError for a recording (all its sequences) with too few usable pairs, and for too few in all."""
    by_recording: dict[str, list[int]] = {}
    for r, data in enumerate(datas):
        by_recording.setdefault(data.recording, []).append(r)
    for recording, rows in by_recording.items():
        usable = sum(pairs.usable[r] for r in rows)
        if usable < MIN_RECORDING_PAIRS:
            dropped = sum((pairs.dropped[r] for r in rows), Counter())
            why = ", ".join(f"{n} {reason}" for reason, n in dropped.most_common()) or "none dropped"
            scans = sum(len(datas[r].times) for r in rows)
            raise AdaptError(
                f"{recording}: {usable} usable pair(s) of consecutive scans ({scans} usable scans in "
                f"{len(rows)} sequence(s); dropped: {why}); adapting needs at least {MIN_RECORDING_PAIRS} per "
                "recording. Give a longer recording, or leave this one out"
            )
    total = sum(pairs.usable)
    if total < MIN_TOTAL_PAIRS:
        raise AdaptError(
            f"{total} usable pairs of consecutive scans in all; adapting needs at least "
            f"{MIN_TOTAL_PAIRS}: give more recordings or longer ones"
        )
