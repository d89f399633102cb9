"""Refit a correlation network's head on frozen trunk features: ``lidarodom refit-head``.

Training shows the head augmented pairs (mirrored, column-rotated, time-scaled, stopped:
``DataConfig``), mixed from several kinds of drive.  The trunk's pooled features of plain
pairs hold more than that head reads from them: refitted on them alone, the head does
better on drives it never saw (BENCHMARKS.md, "The bundled model").  The
trunk stays as it is, so its features are computed once per pair and the head (the
estimate head and the sigma head, with the training's own loss) trains on them in
seconds per epoch: a full epoch of the network costs minutes.

Only a network that splits into ``pooled_features`` and ``head_forward`` can be refitted
(``corrnet``).  The result is a checkpoint of the same model with new head weights and no
training state; its sigma factors are gone with the old head, so ``lidarodom calibrate``
comes next (docs/training.md, "Refitting the head").
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import open_store
from lidarodom.inference.recording import check_stored_rows
from lidarodom.models.checkpoint import Checkpoint, build_model, load_checkpoint, save_checkpoint
from lidarodom.sensors import sensor_rule
from lidarodom.training.losses import motion_loss

__all__ = ["HeadRefitConfig", "HeadRefitResult", "pooled_features", "refit_head", "summary_lines"]

log = logging.getLogger(__name__)


class HeadRefitConfig(BaseModel):
    """How the head is refitted (AdamW on the training's loss, the trunk frozen)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    epochs: int = Field(40, ge=1, description="passes over the cached features")
    lr: float = Field(1e-3, gt=0, description="the peak: it falls on a cosine to 0 over the epochs")
    weight_decay: float = Field(1e-2, ge=0)
    batch_size: int = Field(256, ge=1)
    seed: int = 0
    roles: list[str] | None = Field(None, description="store roles whose pairs refit the head; None: every sequence")
    any_sensor: bool = Field(False, description="refit a single-sensor model on another sensor's scans anyway")


class HeadRefitResult(BaseModel):
    """What a refit did: written into the checkpoint's metrics as ``head_refit``."""

    source: str
    source_sha256: str  # the source file's, so that "default" stays traceable once it is replaced
    stores: list[str]
    pairs: int
    epochs: int
    first_epoch_loss: float
    last_epoch_loss: float
    config: HeadRefitConfig


def pooled_features(model: torch.nn.Module, dataset: PairDataset, *, batch_size: int = 256) -> torch.Tensor:
    """(N, 2, K) pooled trunk features (left, right sector view) of every pair of ``dataset``, in eval mode."""
    model.eval()
    parts = []
    with torch.no_grad():
        for start in range(0, len(dataset), batch_size):
            x, _ = dataset.get_batch(np.arange(start, min(start + batch_size, len(dataset))))
            left, right = model.pooled_features(torch.as_tensor(x, dtype=torch.float32))
            parts.append(torch.stack([left, right], dim=1))  # (B, 2, K)
    return torch.cat(parts)


def _datasets(ckpt: Checkpoint, stores: Sequence[str | os.PathLike], cfg: HeadRefitConfig) -> list[PairDataset]:
    """Every store opened and checked (spec, pairs, the sensor rule) before the trunk runs on any of them."""
    datasets, roles = [], cfg.roles
    for path in stores:
        dataset = PairDataset(open_store(path), roles=roles, mirror=False, spec=ckpt.image_spec)
        if len(dataset) == 0:
            raise ValueError(f"{path}: no pair to refit the head on (roles {roles or 'any'})")
        for warning in sensor_rule(ckpt.sensors, dataset.store.sensors, where=str(path), any_sensor=cfg.any_sensor):
            log.warning("%s", warning)
        for k in dataset.sequence_indices:  # the data half of the rule, as evaluate and predict apply it
            check_stored_rows(dataset.store, dataset.store.sequences[k])
        used = sorted({dataset.store.sequences[k].role for k in dataset.sequence_indices})
        if "test" in used:
            log.warning("%s: refitting on sequences of role 'test' too; never evaluate on them", path)
        datasets.append(dataset)
    return datasets


def _training_data(model, ckpt: Checkpoint, datasets: list[PairDataset]) -> tuple:
    """Cached features (N, 2, K), standardised labels (N, 2) and the keys of the sequences used."""
    features, labels, keys = [], [], []
    for dataset in datasets:
        log.info("%s: trunk features of %d pairs", dataset.store.root, len(dataset))
        features.append(pooled_features(model, dataset))
        labels.append(torch.as_tensor(dataset.reference_labels, dtype=torch.float32))  # what the network reads
        keys += [dataset.store.sequences[k].key for k in dataset.sequence_indices]
    mean, std = torch.tensor(ckpt.target_mean), torch.tensor(ckpt.target_std)
    return torch.cat(features), (torch.cat(labels) - mean) / std, keys


def _fit(model, features, targets, cfg: HeadRefitConfig, loss_of, on_epoch) -> list[float]:
    """AdamW over the head's parameters (the estimate head and the sigma head), the learning rate on a
    cosine from ``cfg.lr`` to 0 over the run; the mean loss per epoch."""
    params = list(model.head.parameters()) + (list(model.sigma_head.parameters()) if model.sigma_head else [])
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    # a constant rate leaves the head wherever its last steps took it (the unseen town's score moved
    # by 10 % from one epoch to the next); decayed to 0 it settles (BENCHMARKS.md)
    steps = cfg.epochs * math.ceil(len(targets) / cfg.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda k: 0.5 * (1 + math.cos(math.pi * min(k / steps, 1))))
    generator = torch.Generator().manual_seed(cfg.seed)
    model.eval()  # the trunk is not run; the head's dropout trains
    model.head.train()
    losses = []
    for epoch in range(cfg.epochs):
        order, total = torch.randperm(len(targets), generator=generator), 0.0
        for start in range(0, len(order), cfg.batch_size):
            batch = order[start : start + cfg.batch_size]
            loss = loss_of(model.head_forward(features[batch, 0], features[batch, 1]), targets[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / len(order))
        if on_epoch:
            on_epoch(epoch + 1, losses[-1])
    model.eval()
    return losses


def _loss(optim: dict) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The training's loss, with the checkpoint's recipe settings (kind, sigma weight, target weights)."""

    def loss_of(outputs: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return motion_loss(
            outputs,
            y,
            optim.get("loss", "mse"),
            sigma_weight=optim.get("sigma_weight", 1.0),
            target_weights=tuple(optim.get("target_weights", (1.0, 1.0))),
        )

    return loss_of


def refit_head(
    checkpoint: str | os.PathLike,
    stores: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    *,
    config: HeadRefitConfig | None = None,
    on_epoch: Callable[[int, float], None] | None = None,
) -> HeadRefitResult:
    """Refit the head of ``checkpoint`` (a path or ``default``) on the plain pairs of ``stores``; write ``out``.

    The trunk's weights are kept bit for bit.  The pairs' drives join the checkpoint's
    training keys, so ``calibrate`` refuses them as held-out data.  ``on_epoch(epoch,
    loss)`` after each epoch.
    """
    from lidarodom.models.bundled import resolve_model_path

    cfg = config or HeadRefitConfig()
    source = resolve_model_path(checkpoint)
    ckpt = load_checkpoint(source)
    model = build_model(ckpt)
    if not (hasattr(model, "pooled_features") and hasattr(model, "head_forward")):
        raise ValueError(f"{checkpoint}: a {ckpt.model_name} cannot be refitted head only; only corrnet splits so")
    if getattr(model, "sigma_head", None) is None:
        # the refit drops the old head's validation figures; only `calibrate` (a sigma head) records new ones
        raise ValueError(f"{checkpoint}: needs a corrnet with a sigma head (sigma=True, sigma_features 'detached')")
    datasets = _datasets(ckpt, stores, cfg)
    with torch.random.fork_rng():  # the seed is the refit's own: the caller's random state is left as it was
        torch.manual_seed(cfg.seed)
        features, targets, keys = _training_data(model, ckpt, datasets)
        optim = ckpt.config.get("optim", {})
        losses = _fit(model, features, targets, cfg, _loss(optim), on_epoch)
    if not (np.isfinite(losses[-1]) and all(torch.isfinite(p).all() for p in model.parameters())):
        raise ValueError(f"the refit diverged (last epoch's loss {losses[-1]}); nothing written: lower --lr")

    result = HeadRefitResult(
        source=str(checkpoint),
        source_sha256=hashlib.sha256(source.read_bytes()).hexdigest(),
        stores=[str(s) for s in stores],
        pairs=len(targets),
        epochs=cfg.epochs,
        first_epoch_loss=losses[0],
        last_epoch_loss=losses[-1],
        config=cfg,
    )
    train_keys = sorted(set(ckpt.split.get("train_keys", [])) | set(keys))
    refitted = replace(
        ckpt,
        model_state={k: v.detach().clone() for k, v in model.state_dict().items()},
        optimizer_state=None,
        schedule_state=None,
        rng_state=None,
        # the old head's validation figures and sigma factors do not describe the new one
        metrics={"head_refit": result.model_dump(mode="json")},
        config={**ckpt.config, "model": {**ckpt.config.get("model", {}), "init": None}} if ckpt.config else {},
        split={**ckpt.split, "train_keys": train_keys},
        sensors=sorted(set(ckpt.sensors) | {s for d in datasets for s in d.store.sensors}),
    )
    save_checkpoint(refitted, Path(out))
    return result


def summary_lines(result: HeadRefitResult, out: Path) -> list[str]:
    """What a refit did (the pairs, the epochs, the loss) and what to run next on the checkpoint ``out``."""
    return [
        f"head refitted on {result.pairs:,} pairs of {len(result.stores)} store(s), {result.epochs} epochs: "
        f"loss {result.first_epoch_loss:.4f} -> {result.last_epoch_loss:.4f}",
        f"written: {out}; next: lidarodom calibrate {out} HELD_OUT --out calibrated.pt",
    ]
