"""The run folder of a training run: its files, its metrics log, its checkpoints, and the resumable state.

RUN/config.json     the resolved TrainConfig
RUN/metrics.jsonl   one JSON line per epoch (losses, validation RMS in km/h and deg/s, lr, samples/s)
RUN/split.json      the train/val/test split
RUN/last.pt         the state after the latest epoch (resumable); RUN/best.pt the best validation epoch

The epochs themselves are :mod:`lidarodom.training.loop`'s; this module only reads and
writes what a run leaves behind, so that a killed run resumes exactly.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn

from lidarodom.data.dataset import check_spec
from lidarodom.data.store import Store
from lidarodom.errors import LidarodomError
from lidarodom.io_utils import atomic_path
from lidarodom.models.checkpoint import Checkpoint, load_checkpoint
from lidarodom.training.config import TrainConfig
from lidarodom.training.runtime import Runtime

__all__ = [
    "RUN_FILES",
    "MetricsLog",
    "TrainError",
    "TrainState",
    "check_left_to_train",
    "discard_failed_run",
    "existing_names",
    "make_checkpoint",
    "open_run_folder",
    "prepare_run_dir",
    "resolve_config",
    "restore_checkpoint",
    "resume_checkpoint",
    "saved_split",
    "write_json",
]

log = logging.getLogger(__name__)


class TrainError(LidarodomError, RuntimeError):
    """A run cannot start or continue (empty data, an existing run without --resume, ...)."""


@dataclass
class TrainState:
    """Counters that a resumed run must continue from (saved as the checkpoint's schedule state)."""

    epoch: int = 0  # epochs completed
    step: int = 0  # optimiser steps completed
    total_steps: int = 0  # the schedule's length
    best_score: float = math.inf
    best_epoch: int = 0
    elapsed_s: float = 0.0  # training + validation time over all invocations


RUN_FILES = ("config.json", "metrics.jsonl", "last.pt", "best.pt", "split.json", "tensorboard")


def prepare_run_dir(run_dir: Path, resume: bool, force: bool = False) -> bool:
    """True when there is a run to resume; a finished or started run is never overwritten silently.

    ``--out`` must be a new or empty folder, or a run (its files only); ``--resume`` needs
    ``last.pt``; ``force`` (``--force``) starts a new run in any folder.
    """
    if run_dir.exists() and not run_dir.is_dir():
        raise TrainError(f"--out {run_dir}: is a file, not a folder; choose a new run folder")
    if not run_dir.is_dir():
        return False
    names = sorted(p.name for p in run_dir.iterdir())
    has_state = (run_dir / "last.pt").is_file()
    run_files = [n for n in names if n in RUN_FILES]
    foreign = [n for n in names if n not in RUN_FILES and not n.startswith(".")]
    if force:
        return has_state and resume
    if foreign:
        raise TrainError(
            f"--out {run_dir}: not a run folder (it holds {', '.join(foreign[:4])}); choose a new folder, "
            "or pass --force to write the run into it"
        )
    if resume:
        if not has_state and run_files:
            raise TrainError(
                f"--resume: {run_dir} has no last.pt to resume from (it holds {', '.join(run_files)}); "
                "nothing was changed. Choose another --out for a new run, or pass --force to overwrite it"
            )
        return has_state
    if run_files:
        raise TrainError(
            f"--out {run_dir}: already holds a run ({', '.join(run_files)}); pass --resume to continue it, "
            "or choose another folder"
        )
    return False


def write_json(path: Path, obj) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1) + "\n")


class MetricsLog:
    """RUN/metrics.jsonl; on resume, lines of epochs after the checkpoint are dropped."""

    def __init__(self, path: Path, keep_through_epoch: int, *, tensorboard: bool = False) -> None:
        self.path = path
        rows = []
        if path.is_file():
            rows = [json.loads(s) for s in path.read_text().splitlines() if s.strip()]
        kept = [r for r in rows if r.get("epoch", 0) <= keep_through_epoch]
        with atomic_path(path) as tmp:
            tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
        self.tb = _tensorboard_writer(path.parent) if tensorboard else None

    def append(self, row: dict) -> None:
        with open(self.path, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        if self.tb is not None:
            for k, v in row.items():
                if isinstance(v, (int, float)) and k not in ("epoch", "step"):
                    self.tb.add_scalar(k, v, row["epoch"])
            self.tb.flush()


def _tensorboard_writer(run_dir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # optional: tensorboard is not a dependency
        log.warning("tensorboard is not installed; logging to metrics.jsonl only")
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


# ----------------------------------------------------------------------------- checkpoints
def _rng_state(rt: Runtime) -> dict:
    state = {"torch": torch.get_rng_state()}
    if rt.device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(rt.device)
    return state


def make_checkpoint(
    core: nn.Module,
    opt,
    state: TrainState,
    cfg: TrainConfig,
    store: Store,
    norm,
    kwargs,
    rt: Runtime,
    metrics: dict,
    split: dict | None = None,
) -> Checkpoint:
    return Checkpoint(
        model_name=cfg.model.name,
        model_kwargs=kwargs,
        spec=store.spec.model_dump(mode="json"),
        target_mean=norm[0],
        target_std=norm[1],
        model_state=core.state_dict(),
        epoch=state.epoch,
        step=state.step,
        optimizer_state=opt.state_dict(),
        schedule_state=asdict(state),
        rng_state=_rng_state(rt),
        metrics=metrics,
        config=cfg.model_dump(mode="json"),
        sensors=store.sensors,
        split=split,
    )


def restore_checkpoint(ckpt: Checkpoint, core: nn.Module, opt, rt: Runtime) -> TrainState:
    core.load_state_dict(ckpt.model_state)
    opt.load_state_dict(ckpt.optimizer_state)
    if ckpt.rng_state:
        torch.set_rng_state(ckpt.rng_state["torch"])
        if "cuda" in ckpt.rng_state and rt.device.type == "cuda":
            torch.cuda.set_rng_state(ckpt.rng_state["cuda"], rt.device)
    return TrainState(**ckpt.schedule_state)


def saved_split(run_dir: Path) -> dict | None:
    path = run_dir / "split.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TrainError(f"{path}: unreadable ({exc}); the run cannot be resumed exactly") from None


def resolve_config(run_dir: Path, config: TrainConfig, resuming: bool, epochs: int | None = None) -> TrainConfig:
    """On resume the saved config rules, except where and how long this invocation runs, and
    ``epochs`` (``--epochs``): the run's new length in all."""
    if not resuming:
        return config
    saved = TrainConfig(**json.loads((run_dir / "config.json").read_text()))
    run = saved.run.model_copy(update={k: getattr(config.run, k) for k in ("device", "threads", "stop_after_epochs")})
    optim = saved.optim.model_copy(update={"epochs": epochs}) if epochs else saved.optim
    return saved.model_copy(update={"run": run, "optim": optim})


def check_left_to_train(run_dir: Path, state: TrainState, cfg: TrainConfig) -> None:
    """TrainError, before anything is written, when a resumed run has nothing left to train.

    It used to show its last epoch at 100 % and end "completed", having trained nothing.
    """
    done, wanted = state.epoch, cfg.optim.epochs
    if done >= wanted:
        raise TrainError(
            f"--resume: {run_dir} already trained {done} of {wanted} epochs; nothing was changed. "
            f"Pass --epochs N with N > {done} to train more"
        )
    budget = cfg.optim.time_budget_s
    if budget and state.elapsed_s >= budget:
        raise TrainError(
            f"--resume: {run_dir} already used its time budget ({state.elapsed_s:.0f} of {budget:g} s, "
            f"{done} of {wanted} epochs); nothing was changed. To train on, fine-tune a new run from it: "
            f"--init {run_dir / 'best.pt'} --out NEW_RUN"
        )


def existing_names(run_dir: Path) -> set[str] | None:
    """The names in ``run_dir`` before a run writes there; None when it does not exist yet."""
    return {p.name for p in run_dir.iterdir()} if run_dir.is_dir() else None


def discard_failed_run(run_dir: Path, before: set[str] | None) -> None:
    """After a failed invocation: remove the run files it created, and the folder if it created that too.

    A run with a ``last.pt`` stays as it is: it resumes from its last epoch (``--resume``).
    Only names that were not in the folder before (``before``, :func:`existing_names`) go.
    """
    if not run_dir.is_dir() or (run_dir / "last.pt").is_file():
        return
    for name in RUN_FILES:
        path = run_dir / name
        if before is not None and name in before:
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        elif path.exists():
            path.unlink()
    if before is None and not any(run_dir.iterdir()):
        run_dir.rmdir()


def open_run_folder(run_dir: Path, cfg: TrainConfig, split: dict, state: TrainState) -> MetricsLog:
    """Rank 0: the resolved config and the split written, the metrics log opened at the run's epoch."""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "config.json", cfg.model_dump(mode="json"))
    write_json(run_dir / "split.json", split)
    return MetricsLog(run_dir / "metrics.jsonl", state.epoch, tensorboard=cfg.run.tensorboard)


def resume_checkpoint(run_dir: Path, store: Store, rt: Runtime) -> Checkpoint:
    """``run_dir/last.pt``, refused when it was trained on another spec or other sensors than ``store``."""
    ckpt = load_checkpoint(run_dir / "last.pt", map_location=rt.device)
    check_spec(ckpt.image_spec, store)  # resuming on a store of another spec would misread its images
    if ckpt.sensors and store.sensors and set(ckpt.sensors) != set(store.sensors):
        raise TrainError(
            f"--resume: the run trained on {', '.join(ckpt.sensors)} data, {store.root} holds "
            f"{', '.join(store.sensors)}; resume on the run's store"
        )
    return ckpt
