"""Training: a store and a config in, a run folder out (docs/training.md).

The run folder (config.json, metrics.jsonl, split.json, last.pt, best.pt) is written by
:mod:`lidarodom.training.run_folder`.

The run is deterministic given its seed and thread count: batch order, augmentation
and dropout are seeded per epoch (and rank), so a run killed after epoch k and
resumed from ``last.pt`` continues exactly as an uninterrupted one.  Under
torchrun each rank trains on a disjoint shard of every epoch and rank 0 alone
validates and writes files.  Run as ``torchrun --nproc_per_node N -m lidarodom train STORE --out RUN``.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import Store, open_store
from lidarodom.inference.finite import NonFiniteEstimateError
from lidarodom.labels import REFERENCE_PERIOD_S
from lidarodom.models import create_model
from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint
from lidarodom.training.augment import augment_batch
from lidarodom.training.config import TrainConfig
from lidarodom.training.finetune import init_checkpoint, with_init_model
from lidarodom.training.losses import motion_loss
from lidarodom.training.optim import clip_groups, lr_at, make_optimizer
from lidarodom.training.run_folder import (
    TrainError,
    TrainState,
    check_left_to_train,
    discard_failed_run,
    existing_names,
    make_checkpoint,
    open_run_folder,
    prepare_run_dir,
    resolve_config,
    restore_checkpoint,
    resume_checkpoint,
    saved_split,
)
from lidarodom.training.runtime import Runtime, resolve_runtime, shutdown_runtime
from lidarodom.training.split import (
    checked_datasets,
    epoch_batches,
    make_datasets,
    make_split,
    pair_periods,
    target_normalisation,
)
from lidarodom.training.validation import validate

__all__ = [
    "TrainError",
    "TrainResult",
    "TrainState",
    "train",
    "make_optimizer",
    "clip_groups",
    "lr_at",
    "make_datasets",
    "target_normalisation",
    "epoch_batches",
]

log = logging.getLogger(__name__)
ProgressFn = Callable[[dict], None]


@dataclass
class TrainResult:
    run_dir: Path
    epochs: int
    steps: int
    best_epoch: int
    best: dict = field(default_factory=dict)  # the metrics row of the best epoch
    last: dict = field(default_factory=dict)
    elapsed_s: float = 0.0
    stopped: str = "completed"  # completed | time budget | stop_after_epochs


# ----------------------------------------------------------------------------- epochs
@dataclass
class _Loop:
    """What every step needs; built once per invocation by :func:`train`."""

    cfg: TrainConfig
    rt: Runtime
    model: nn.Module  # DDP-wrapped under torchrun
    core: nn.Module  # the bare network (checkpoints, validation)
    opt: torch.optim.Optimizer
    scaler: torch.amp.GradScaler
    train_ds: PairDataset
    val_ds: PairDataset
    mean: torch.Tensor
    std: torch.Tensor
    progress: ProgressFn | None
    started: float = field(default_factory=time.perf_counter)  # this invocation's start, for the time budget
    elapsed_before: float = 0.0  # run time of earlier invocations (resume)
    periods: np.ndarray | None = None  # (len(train_ds),) time step of each training sample [s]
    # (len(train_ds),) nominal period / reference period: the labels' factor to what the network reads
    rate_ratio: np.ndarray | None = None
    split: dict = field(default_factory=dict)  # the train/val/test split record (split.json)


def _train_step(loop: _Loop, x: torch.Tensor, y: torch.Tensor, lr: float) -> torch.Tensor:
    rt, opt = loop.rt, loop.opt
    x = x.to(rt.device, non_blocking=True)  # (B, 2, H, W)
    if rt.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    y = (y.to(rt.device) - loop.mean) / loop.std  # (B, 2) standardised
    for group in opt.param_groups:
        group["lr"] = lr
    with rt.autocast():
        out = loop.model(x)
    optim = loop.cfg.optim
    loss = motion_loss(out.float(), y, optim.loss, sigma_weight=optim.sigma_weight, target_weights=optim.target_weights)
    opt.zero_grad(set_to_none=True)
    loop.scaler.scale(loss).backward()
    if loop.cfg.optim.grad_clip:
        loop.scaler.unscale_(opt)
        for params in clip_groups(loop.core):
            nn.utils.clip_grad_norm_(params, loop.cfg.optim.grad_clip)
    loop.scaler.step(opt)
    loop.scaler.update()
    return loss.detach()


def _run_epoch(loop: _Loop, state: TrainState, epoch: int) -> dict:
    """One pass over this rank's shard; returns the mean loss and throughput."""
    cfg, rt = loop.cfg, loop.rt
    batches = epoch_batches(
        len(loop.train_ds), cfg.data.batch_size, seed=cfg.run.seed, epoch=epoch, rank=rt.rank, world_size=rt.world_size
    )
    torch.manual_seed(cfg.run.seed * 1_000_003 + epoch * 1009 + rt.rank)  # dropout of this epoch
    aug = np.random.default_rng([cfg.run.seed, epoch, rt.rank, 7])
    loop.model.train()
    loss_sum, n_seen, t0 = torch.zeros((), device=rt.device), 0, time.perf_counter()
    first_bad = torch.full((1,), -1.0, device=rt.device)  # the first step whose loss was not finite (-1: none)
    for i, idx in enumerate(batches):
        progress = _progress(loop, state)
        if progress >= 1.0:
            break
        x, y = loop.train_ds.get_batch(idx)  # (B, 2, H, W), (B, 2) SI
        augment_batch(x, y, loop.periods[idx], cfg.data, aug, loop.train_ds.spec)
        y *= torch.from_numpy(loop.rate_ratio[idx]).float()[:, None]  # SI -> per scan at the reference period
        loss = _train_step(loop, x, y, lr_at(progress, cfg.optim))
        first_bad = _mark_nonfinite(first_bad, loss, state.step + 1)
        if rt.device.type == "cpu" or i % 5 == 4 or i == len(batches) - 1:  # a GPU is not synced every step
            _check_finite_loss(loop, first_bad, epoch + 1)
        loss_sum += loss * len(idx)
        n_seen += len(idx)
        state.step += 1
        if loop.progress and rt.is_main and (i % 5 == 4 or i == len(batches) - 1):
            rate = n_seen * rt.world_size / (time.perf_counter() - t0)
            loop.progress(
                {
                    "event": "step",
                    "epoch": epoch + 1,
                    "step": state.step,
                    "total_steps": state.total_steps,
                    "progress": min(_progress(loop, state, sync=False), 1.0),  # after this step: ends at 100 %
                    "loss": float(loss),
                    "lr": lr_at(progress, cfg.optim),
                    "samples_per_s": rate,
                }
            )
    seconds = time.perf_counter() - t0
    return {
        "train_loss": float(loss_sum) / max(n_seen, 1),
        "samples_per_s": n_seen * rt.world_size / seconds,
        "epoch_time_s": seconds,
    }


def _mark_nonfinite(first_bad: torch.Tensor, loss: torch.Tensor, step: int) -> torch.Tensor:
    """``first_bad`` with ``step`` recorded if it is the first whose loss is NaN or inf (on the device: no sync)."""
    bad = ~torch.isfinite(loss.detach()).reshape(1)
    return torch.where(bad & (first_bad < 0), torch.full_like(first_bad, step), first_bad)


def _check_finite_loss(loop: _Loop, first_bad: torch.Tensor, epoch: int) -> None:
    """TrainError naming the step and the setting once a loss was NaN or inf (on any rank: all stop together).

    A diverged network trains NaNs from then on, validates as never best and leaves no best.pt,
    while the run used to end "completed".
    """
    flag = first_bad.clone()
    if loop.rt.distributed:
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)  # every rank sees a step >= 0 if any rank diverged
    step = int(flag.item())
    if step >= 0:
        raise TrainError(_diverged(loop, f"the loss is not finite at epoch {epoch}, step {step}"))


def _diverged(loop: _Loop, what: str) -> str:
    hint = ', or run.precision = "fp32"' if loop.rt.amp_dtype == torch.float16 else ""
    return f"{what}: the training diverged; lower optim.lr (now {loop.cfg.optim.lr:g}){hint}"


def _progress(loop: _Loop, state: TrainState, *, sync: bool = True) -> float:
    """Fraction of the run done: steps of the schedule, or elapsed time of a time budget if that is further.

    With a budget the schedule runs on the clock, so a machine that slows down (a
    shared CPU) still gets a complete one-cycle; rank 0's clock is broadcast so all
    ranks use one learning rate and stop together.
    """
    p = state.step / state.total_steps
    budget = loop.cfg.optim.time_budget_s
    if budget:
        elapsed = loop.elapsed_before + time.perf_counter() - loop.started
        clock = torch.tensor([elapsed / budget], dtype=torch.float64)
        if loop.rt.distributed and sync:
            dist.broadcast(clock, src=0)
        p = max(p, float(clock))
    return p


# ----------------------------------------------------------------------------- the run
def train(
    store: Store | str | os.PathLike,
    run_dir: str | os.PathLike,
    config: TrainConfig | None = None,
    *,
    resume: bool = False,
    progress: ProgressFn | None = None,
    force: bool = False,
    epochs: int | None = None,
) -> TrainResult:
    """Train on ``store`` into ``run_dir``; ``resume=True`` continues from ``run_dir/last.pt``.

    ``force=True`` writes into a folder that is not (only) a run folder, replacing a run there.
    ``epochs``: with ``resume``, the run's new length in all (else its saved ``optim.epochs``);
    a resumed run with nothing left to train is refused.  An invocation that fails removes
    the files it wrote, unless the run has a ``last.pt`` to resume from.

    ``progress(event)`` receives dicts with ``event`` = ``start``, ``step`` (with
    ``progress`` in [0, 1]) and ``epoch`` (rank 0 only).  Under torchrun (``WORLD_SIZE > 1``) this joins the
    process group and every rank must call it.
    """
    store = store if isinstance(store, Store) else open_store(store)
    run_dir = Path(run_dir)
    config = config or TrainConfig()
    rt = resolve_runtime(config.run)
    before = existing_names(run_dir)
    try:
        return _train(store, run_dir, config, rt, resume, progress, force, epochs)
    except BaseException:
        if rt.is_main:  # a failed command leaves nothing behind, but a run it can resume
            discard_failed_run(run_dir, before)
        raise
    finally:
        shutdown_runtime(rt)


def _build(store: Store, cfg: TrainConfig, rt: Runtime) -> tuple[nn.Module, dict]:
    kwargs = {**cfg.model.kwargs, "input_shape": [2, *store.spec.shape]}
    torch.manual_seed(cfg.run.seed)  # identical initial weights on every rank
    core = create_model(cfg.model.name, **kwargs).to(rt.device)
    if rt.channels_last:
        core = core.to(memory_format=torch.channels_last)
    return core, kwargs


def _train(
    store: Store,
    run_dir: Path,
    config: TrainConfig,
    rt: Runtime,
    resume: bool,
    progress: ProgressFn | None,
    force: bool = False,
    epochs: int | None = None,
) -> TrainResult:
    resuming = prepare_run_dir(run_dir, resume, force)
    rt.barrier()  # every rank checked the folder before rank 0 writes to it
    cfg = resolve_config(run_dir, config, resuming, epochs)
    split = (saved_split(run_dir) if resuming else None) or make_split(store, cfg.data)
    train_ds, val_ds, test_ds = checked_datasets(store, cfg, split, rt.world_size)
    init = init_checkpoint(cfg, store) if not resuming else None
    cfg = with_init_model(cfg, init)
    core, kwargs = _build(store, cfg, rt)
    if init:
        core.load_state_dict(init.model_state)
    opt = make_optimizer(core, cfg.optim)
    ckpt = resume_checkpoint(run_dir, store, rt) if resuming else None
    start = ckpt or init  # a fine-tuned network keeps the output scale it was trained with
    norm = (
        (start.target_mean, start.target_std)
        if start
        else target_normalisation(train_ds, cfg.optim.standardise_targets)
    )
    state = restore_checkpoint(ckpt, core, opt, rt) if ckpt else TrainState()
    if ckpt:
        check_left_to_train(run_dir, state, cfg)  # before anything is written
    if not ckpt or cfg.optim.epochs != ckpt.config.get("optim", {}).get("epochs"):  # new, or a new length
        state.total_steps = cfg.optim.epochs * len(
            epoch_batches(len(train_ds), cfg.data.batch_size, seed=0, epoch=0, rank=0, world_size=rt.world_size)
        )
    model = nn.parallel.DistributedDataParallel(core) if rt.distributed else core
    loop = _Loop(
        cfg,
        rt,
        model,
        core,
        opt,
        torch.amp.GradScaler(rt.device.type, enabled=rt.amp_dtype == torch.float16),
        train_ds,
        val_ds,
        torch.tensor(norm[0], device=rt.device),
        torch.tensor(norm[1], device=rt.device),
        progress,
        elapsed_before=state.elapsed_s,
        periods=pair_periods(train_ds),
        rate_ratio=(train_ds.nominal_periods / REFERENCE_PERIOD_S).astype(np.float32),
    )
    loop.split = split
    mlog = None
    if rt.is_main:
        mlog = open_run_folder(run_dir, cfg, split, state)
        if progress:
            progress(_start_event(loop, state, len(test_ds)))
    stopped, rows = _epochs(loop, state, store, norm, kwargs, run_dir, mlog)
    best = next((r for r in rows if r["epoch"] == state.best_epoch), {})
    if not best and (run_dir / "best.pt").is_file():
        best = load_checkpoint(run_dir / "best.pt").metrics
    return TrainResult(
        run_dir, state.epoch, state.step, state.best_epoch, best, rows[-1] if rows else {}, state.elapsed_s, stopped
    )


def _start_event(loop: _Loop, state: TrainState, test_pairs: int) -> dict:
    cfg, rt = loop.cfg, loop.rt
    return {
        "event": "start",
        "epochs": cfg.optim.epochs,
        "start_epoch": state.epoch,
        "step": state.step,
        "total_steps": state.total_steps,
        "train_samples": len(loop.train_ds),
        "val_samples": len(loop.val_ds),
        "test_pairs": test_pairs,
        "split": loop.split["description"],
        "model": cfg.model.name,
        "parameters": sum(p.numel() for p in loop.core.parameters()),
        "device": str(rt.device),
        "precision": rt.precision,
        "world_size": rt.world_size,
    }


def _epochs(loop: _Loop, state: TrainState, store: Store, norm, kwargs, run_dir: Path, mlog) -> tuple[str, list]:
    """The epoch loop: train, validate and save on rank 0, stop on schedule, budget or stop_after_epochs."""
    cfg, rt, rows, first_epoch = loop.cfg, loop.rt, [], state.epoch
    for epoch in range(first_epoch, cfg.optim.epochs):
        if _progress(loop, state) >= 1.0:
            return ("time budget" if state.step < state.total_steps else "completed"), rows
        t0 = time.perf_counter()
        row = {"epoch": epoch + 1, **_run_epoch(loop, state, epoch)}
        state.epoch = epoch + 1
        if rt.is_main:
            try:
                row |= validate(loop.core, loop.val_ds, loop.mean, loop.std, rt.device, cfg)
            except NonFiniteEstimateError:  # weights went non-finite on the epoch's last steps
                raise TrainError(
                    _diverged(loop, f"the network's estimates are not finite after epoch {epoch + 1}")
                ) from None
            if not math.isfinite(row["val_loss"]):
                raise TrainError(_diverged(loop, f"the validation loss is {row['val_loss']} after epoch {epoch + 1}"))
            state.elapsed_s += time.perf_counter() - t0
            row |= {
                "step": state.step,
                "lr": lr_at(_progress(loop, state, sync=False), cfg.optim),
                "elapsed_s": state.elapsed_s,
                "best": row["val_loss"] < state.best_score,
            }
            if row["best"]:
                state.best_score, state.best_epoch = row["val_loss"], state.epoch
            ckpt = make_checkpoint(loop.core, loop.opt, state, cfg, store, norm, kwargs, rt, row, loop.split)
            save_checkpoint(ckpt, run_dir / "last.pt")
            if row["best"]:
                save_checkpoint(ckpt, run_dir / "best.pt")
            mlog.append(row)
            rows.append(row)
            if loop.progress:
                loop.progress({"event": "epoch", **row})
        rt.barrier()
        done_here = epoch + 1 - first_epoch
        if cfg.run.stop_after_epochs and done_here >= cfg.run.stop_after_epochs and state.epoch < cfg.optim.epochs:
            return "stop_after_epochs", rows
    return "completed", rows
