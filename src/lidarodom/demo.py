"""The demo: simulate the ``demo`` drives into a store, train the ``demo`` recipe, evaluate.

``run_demo(out_dir)`` does the whole job with a fixed amount of work (the recipe's
epochs, seeds), so it gives the same figures on any machine, and writes, under ``out_dir``::

    store/          the dataset store, rendered straight from the simulator (``lidarodom simulate
                    --store``: only the rays the data image uses, no scans on disk; reused when
                    complete for the same preset and seed)
    run/            the training run (config.json, metrics.jsonl, best.pt, last.pt)
    evaluation/     ``lidarodom evaluate`` of best.pt on the test drive (mirror averaging, the constant
                    and zero baselines): predictions*.csv, metrics.json, figures, report.md/.html
    speed.png       prediction vs truth over the test drive, area B shaded (paper Figure 6)
    yaw_rate.png    the same for the yaw rate (paper Figure 7)
    report.md       a short report; metrics.json the numbers (km/h, deg/s)
    lidarodom-demo.json
                    the mark of a folder the demo wrote, written before anything else: such a
                    folder is reused; any other folder that is not empty is refused unless
                    ``force`` (the demo replaces the files above and deletes ``run/``)

The test figures are those of :func:`lidarodom.evaluation.evaluate`, so the demo and
``lidarodom evaluate`` report the same numbers for the same checkpoint.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, Field

from lidarodom.data.store import open_store
from lidarodom.evaluation.metrics import PAPER_TEST_RMS, PAPER_TRAIN_RMS, motion_metrics, to_report_units
from lidarodom.inference.predictor import Predictor
from lidarodom.io_utils import atomic_path, save_figure
from lidarodom.training.config import TrainConfig, load_config
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

if TYPE_CHECKING:  # the training and the evaluation load torch: imported on use (the CLI reads DemoOptions)
    from lidarodom.evaluation import EvaluationResult

__all__ = [
    "DEMO_BASELINES",
    "DEMO_FOLDER_MARKER",
    "STAGES",
    "DemoOptions",
    "DemoResult",
    "check_demo_folder",
    "comparison_rows",
    "comparison_table",
    "evaluate_test_drive",
    "plot_test_drive",
    "progress_view",
    "run_demo",
    "summary_lines",
]

log = logging.getLogger(__name__)
ProgressFn = Callable[[dict], None]
EVAL_RESERVE_S = 30.0  # kept back from training for evaluation, plots and the report
# the cheap floors only: KISS-ICP would re-read and register every test scan (~17 ms each) inside the budget
DEMO_BASELINES = ("constant", "zero")
DEMO_MARKER = "demo.json"  # in the store: the preset and seed it was simulated with, written once complete
DEMO_FOLDER_MARKER = "lidarodom-demo.json"  # in the demo's folder: it is the demo's own to overwrite
_FOLDER_MARK = {"format": "lidarodom-demo", "version": 1}


class DemoOptions(BaseModel):
    """The options of ``lidarodom demo`` (each description is its command-line help)."""

    out: Path = Field(
        Path("demo_out"),
        description="Folder for the store, run, plots and report: new, empty, or one the demo wrote (it holds "
        "lidarodom-demo.json), which it reuses.",
    )
    budget: float | None = Field(
        None, description="Fit the training into this many seconds in all (default: the demo recipe's fixed epochs)."
    )
    seed: int = Field(0, description="Seed of the simulation and the training.")
    preset: str = Field("demo", description="Simulator preset: demo (default) or tiny (a quick check).")
    config: str = Field(
        "demo",
        description="Training recipe: demo (fine-tune the bundled model, one epoch) or demo-scratch "
        "(odonet, 50 epochs).",
    )
    force: bool = Field(
        False,
        description="Write into a folder the demo did not write: its report.md, metrics.json, speed.png, "
        "yaw_rate.png, store/, run/ and evaluation/ are replaced.",
    )


@dataclass
class DemoResult:
    out_dir: Path
    test: dict  # {"speed_kmh": stats, "yaw_rate_degs": stats} on the whole test drive
    by_area: dict  # area tag -> the same
    train_rms: dict  # RMS on the training drive (the paper's "learning RMS")
    timings_s: dict
    files: dict = field(default_factory=dict)
    filtered: dict | None = None  # the test drive through the causal filter (a model with sigmas), as ``test``
    smoothed: dict | None = None  # the same through the offline smoother

    @property
    def beats_paper(self) -> bool:
        return (
            self.test["speed_kmh"]["rms"] < PAPER_TEST_RMS["speed_kmh"]
            and self.test["yaw_rate_degs"]["rms"] < PAPER_TEST_RMS["yaw_rate_degs"]
        )


def comparison_rows(result: DemoResult) -> list[tuple[str, float, float, tuple[bool, bool] | None]]:
    """The RMS of the demo beside the paper's, one row each: (label, speed km/h, yaw rate deg/s, beats).

    ``beats``: whether the demo's test speed and yaw rate are each below the paper's (the demo's
    test row only; None elsewhere).  Rows: the test drive, each area of it, the same estimates causally
    filtered and smoothed offline (where the model has sigmas), then the paper's and the training drive's.
    """

    def rms(m: dict) -> tuple[float, float]:
        return m["speed_kmh"]["rms"], m["yaw_rate_degs"]["rms"]

    paper_test, paper_train = PAPER_TEST_RMS, PAPER_TRAIN_RMS
    test = rms(result.test)
    rows = [("demo, test drive", *test, (test[0] < paper_test["speed_kmh"], test[1] < paper_test["yaw_rate_degs"]))]
    rows += [(f"  of which area {area}", *rms(m), None) for area, m in result.by_area.items()]
    for label, f in (("causally filtered", result.filtered), ("smoothed offline", result.smoothed)):
        if f:
            rows.append((f"  the same, {label}", *rms(f), None))
    rows.append(("paper, test drive", paper_test["speed_kmh"], paper_test["yaw_rate_degs"], None))
    rows.append(("demo, training drive", result.train_rms["speed_kmh"], result.train_rms["yaw_rate_degs"], None))
    rows.append(("paper, training drive", paper_train["speed_kmh"], paper_train["yaw_rate_degs"], None))
    return rows


STAGES = {  # each stage of run_demo's progress events: its bar's description
    "simulate": "simulate the drives into the store",
    "train": "train",
    "evaluate": "evaluate on the test drive",
}


def progress_view(event: dict) -> tuple[list[tuple[str, dict]], str | None]:
    """What one of :func:`run_demo`'s progress events shows: (the bars to update, each (stage, its fields:
    total, completed, info), a line to print or None).  A stage's bar counts to 1.0 until it knows its total."""
    stage, kind = event["stage"], event.get("event")
    if stage == "simulate":
        info = f"{event['done']:,}/{event['total']:,} frames"
        return [(stage, {"total": event["total"], "completed": event["done"], "info": info})], None
    if stage == "train" and kind == "step":
        info = f"epoch {event['epoch']}, {event['samples_per_s']:.0f} samples/s, loss {event['loss']:.3f}"
        return [(stage, {"completed": event["progress"], "info": info})], None
    if stage == "train" and kind == "epoch":
        rms = f"{event['val_rms_speed_kmh']:.2f} km/h, {event['val_rms_yaw_degs']:.2f} deg/s"
        return [], f"  epoch {event['epoch']}: validation RMS {rms}"
    if stage == "evaluate":
        return [("train", {"completed": 1.0}), (stage, {"completed": 0.5})], None
    return [], None


def comparison_table(result: DemoResult) -> dict:
    """:func:`comparison_rows` as the summary table: title, headers, rows (text), right-justified columns."""
    rows = [(label, f"{speed:.2f}", f"{yaw:.2f}") for label, speed, yaw, _ in comparison_rows(result)]
    title = "RMS error: this demo (simulated) beside the paper (real data)"
    return {"title": title, "headers": ("", "speed [km/h]", "yaw rate [deg/s]"), "rows": rows, "right": True}


def summary_lines(result: DemoResult) -> list[str]:
    """The lines after the table: whether the demo beats the paper, the time taken, the files written."""
    verdict = "beats both" if result.beats_paper else "does not beat both"
    t = result.timings_s
    lines = [
        f"{verdict} of the paper's test figures; {t['total']:.0f} s in all "
        f"(simulate into the store {t['simulate']:.0f} s, train {t['train']:.0f} s)"
    ]
    return lines + [f"  {name:<14} {path}" for name, path in result.files.items()]


def _simulate(store_dir: Path, preset: str, seed: int, progress: ProgressFn | None) -> None:
    """The preset's drives rendered straight into the store (only the rays the data image uses).

    A complete earlier demo store of the same preset and seed is reused; any other is replaced.
    """
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    marker = store_dir / DEMO_MARKER
    if marker.is_file() and json.loads(marker.read_text()) == {"preset": preset, "seed": seed}:
        log.info("reusing the demo store %s", store_dir)
        return
    shutil.rmtree(store_dir, ignore_errors=True)
    sim = Simulation(make_preset(preset, seed=seed))
    total, done = sim.n_frames, {}

    def on_progress(name: str, k: int, _n: int) -> None:
        done[name] = k
        if progress:
            progress({"stage": "simulate", "done": sum(done.values()), "total": total})

    stream_to_store(sim, store_dir, on_progress=on_progress)
    _write(marker, json.dumps({"preset": preset, "seed": seed}))  # last: the store is complete


def _is_demo_folder(out: Path) -> bool:
    """Whether ``out`` carries the demo's mark (or, written before the mark, a demo store)."""
    try:
        if json.loads((out / DEMO_FOLDER_MARKER).read_text()) == _FOLDER_MARK:
            return True
    except (OSError, ValueError):
        pass
    return (out / "store" / DEMO_MARKER).is_file()


def check_demo_folder(out_dir: str | os.PathLike, *, force: bool = False) -> None:
    """ValueError unless ``out_dir`` is new, empty or a folder the demo wrote (``force``: any folder).

    The demo replaces report.md, metrics.json, the plots, ``store/``, ``run/`` and ``evaluation/``:
    in a folder of the user's, those would be theirs.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file; give a folder for the demo's outputs")
    if force or not out.is_dir() or _is_demo_folder(out):
        return
    names = sorted(p.name for p in out.iterdir())
    if names:
        shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
        raise ValueError(
            f"--out {out}: not empty and not a lidarodom demo folder (it holds {shown}; a demo folder holds "
            f"{DEMO_FOLDER_MARKER}); the demo would replace its report, plots, store/ and run/. "
            "Choose a new --out, or pass --force"
        )


def evaluate_test_drive(
    checkpoint: str | os.PathLike,
    store_dir: str | os.PathLike,
    report_dir: str | os.PathLike,
    *,
    progress: ProgressFn | None = None,
) -> EvaluationResult:
    """``lidarodom evaluate`` of ``checkpoint`` on the store's test drive, with mirror averaging as in training."""
    from lidarodom.evaluation import evaluate

    on_step = (lambda step: progress({"stage": "evaluate", "step": step})) if progress else None
    return evaluate(
        checkpoint, store_dir, report_dir, baselines=list(DEMO_BASELINES), roles=["test"], mirror=True, on_step=on_step
    )


def _test_metrics(evaluation: EvaluationResult) -> tuple[dict, dict]:
    """The network's metrics on the whole test drive and per known area (report units)."""
    network = evaluation.metrics["models"]["network"]
    by_area = {area: m for area, m in sorted(network["per_area"].items()) if area != "unknown"}
    return network["overall"], by_area


def _training_rms(checkpoint: Path, store, max_pairs: int = 1500) -> dict:
    """RMS over (an even subsample of) the training drive, the paper's 'learning RMS'."""
    from lidarodom.data.dataset import PairDataset

    ds = PairDataset(store, roles=["train"])
    idx = np.linspace(0, len(ds) - 1, min(max_pairs, len(ds))).astype(int)
    x, y = ds.get_batch(idx)
    p = Predictor.from_checkpoint(checkpoint, mirror=True).predict_batch(x, batch_size=512)
    m = to_report_units(motion_metrics(p, y.numpy().astype(np.float64)))
    return {"speed_kmh": m["speed_kmh"]["rms"], "yaw_rate_degs": m["yaw_rate_degs"]["rms"]}


def plot_test_drive(evaluation: EvaluationResult, *, quantity: str):
    """Prediction vs truth over the test drive like the paper's Figure 6 (speed) or 7 (yaw rate)."""
    from lidarodom.evaluation.plots import plot_time_series

    col, scale, unit, name = (
        (0, MPS_TO_KMH, "km/h", "speed") if quantity == "speed" else (1, RADS_TO_DEGS, "deg/s", "yaw rate")
    )
    key = "speed_kmh" if quantity == "speed" else "yaw_rate_degs"
    table, pred = evaluation.table, evaluation.predictions["network"]
    unseen = table["unseen"]
    return plot_time_series(
        table["t"] - table["t"][0],
        table["truth"][:, col] * scale,
        pred[:, col] * scale,
        quantity=name,
        unit=unit,
        unseen=unseen if unseen.any() else None,
        title=f"test drive (paper: {PAPER_TEST_RMS[key]} {unit}) — ",
    )


def _report(result: DemoResult, cfg: TrainConfig, train_info: dict) -> str:
    t, a = result.test, result.by_area
    lines = [
        "# lidarodom demo",
        "",
        f"Model `{cfg.model.name}`, recipe `{cfg.recipe}`, {train_info['epochs']} epochs in "
        f"{result.timings_s['train']:.0f} s; total {result.timings_s['total']:.0f} s.",
        "",
        "| | speed RMS [km/h] | yaw rate RMS [deg/s] |",
        "|---|---:|---:|",
        f"| this demo, whole test drive | {t['speed_kmh']['rms']:.2f} | {t['yaw_rate_degs']['rms']:.2f} |",
    ]
    for area, m in a.items():
        lines.append(
            f"| this demo, test drive in area {area} | {m['speed_kmh']['rms']:.2f} | {m['yaw_rate_degs']['rms']:.2f} |"
        )
    lines += [
        f"| paper, test drive (real data) | {PAPER_TEST_RMS['speed_kmh']} | {PAPER_TEST_RMS['yaw_rate_degs']} |",
        f"| this demo, training drive | {result.train_rms['speed_kmh']:.2f} | "
        f"{result.train_rms['yaw_rate_degs']:.2f} |",
        f"| paper, training drive | {PAPER_TRAIN_RMS['speed_kmh']} | {PAPER_TRAIN_RMS['yaw_rate_degs']} |",
        "",
        "Area B was never driven in training. Figures: `speed.png`, `yaw_rate.png`; numbers: "
        "`metrics.json`. The full evaluation (per speed band, drift, baselines, every figure) is in "
        "`evaluation/report.html`. The paper's figures are on real data, ours on the simulator's "
        "`demo` preset, so the comparison is indicative only.",
        "",
    ]
    return "\n".join(lines)


def run_demo(
    out_dir: str | os.PathLike = "demo_out",
    *,
    budget_s: float | None = None,
    seed: int = 0,
    preset: str = "demo",
    config: TrainConfig | None = None,
    progress: ProgressFn | None = None,
    force: bool = False,
) -> DemoResult:
    """Simulate into the store, train, evaluate, plot and report.

    The training is sized by work, the ``demo`` recipe's epochs (and its ``model.init``),
    so the figures are the same on any machine; ``budget_s`` instead fits the training
    into what is left of that many seconds (faster machines then train more).
    ``out_dir`` must be new, empty or the demo's own (:func:`check_demo_folder`) unless ``force``.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    check_demo_folder(out, force=force)
    out.mkdir(parents=True, exist_ok=True)
    _write(out / DEMO_FOLDER_MARKER, json.dumps(_FOLDER_MARK))  # first: the folder is the demo's from now on
    timings: dict[str, float] = {}
    try:
        _simulate(out / "store", preset, seed, progress)
    except ImportError as exc:  # a missing optional package is the simulator's (the demo runs on it): say so
        raise ImportError(f"the simulator is not available ({exc})") from None
    timings["simulate"] = time.perf_counter() - t0  # straight into the store: no build stage
    store = open_store(out / "store")
    cfg = (config or load_config("demo")).with_overrides(**{"run.seed": seed})
    if budget_s is not None:
        train_budget = max(budget_s - (time.perf_counter() - t0) - EVAL_RESERVE_S, 10.0)
        cfg = cfg.with_overrides(**{"optim.time_budget_s": min(cfg.optim.time_budget_s or train_budget, train_budget)})
    shutil.rmtree(out / "run", ignore_errors=True)  # the demo always trains afresh
    t_train = time.perf_counter()
    from lidarodom.training.loop import train

    trained = train(
        store, out / "run", cfg, progress=(lambda e: progress({"stage": "train", **e})) if progress else None
    )
    timings["train"] = time.perf_counter() - t_train
    if progress:
        progress({"stage": "evaluate"})
    ckpt = out / "run" / "best.pt"
    t_eval = time.perf_counter()
    evaluation = evaluate_test_drive(ckpt, out / "store", out / "evaluation", progress=progress)
    test, by_area = _test_metrics(evaluation)
    result = DemoResult(out, test, by_area, _training_rms(ckpt, store), timings)
    result.filtered = evaluation.metrics["models"].get("filtered", {}).get("overall")
    result.smoothed = evaluation.metrics["models"].get("smoothed", {}).get("overall")
    result.files = {
        "speed_plot": save_figure(plot_test_drive(evaluation, quantity="speed"), out / "speed.png"),
        "yaw_rate_plot": save_figure(plot_test_drive(evaluation, quantity="yaw_rate"), out / "yaw_rate.png"),
        "report": out / "report.md",
        "metrics": out / "metrics.json",
        "run": out / "run",
        "evaluation": evaluation.out_dir,
    }
    timings["evaluate"] = time.perf_counter() - t_eval
    timings["total"] = time.perf_counter() - t0
    _write(out / "report.md", _report(result, cfg, {"epochs": trained.epochs}))
    _write(
        out / "metrics.json",
        json.dumps(
            {
                "test": result.test,
                "by_area": result.by_area,
                "train_rms": result.train_rms,
                "paper_test_rms": PAPER_TEST_RMS,
                "paper_train_rms": PAPER_TRAIN_RMS,
                "beats_paper": result.beats_paper,
                "timings_s": timings,
                "epochs": trained.epochs,
                "stopped": trained.stopped,
                "preset": preset,
                "seed": seed,
                "config": cfg.model_dump(mode="json"),
            },
            indent=1,
        ),
    )
    return result


def _write(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
