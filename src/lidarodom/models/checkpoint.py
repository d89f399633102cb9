"""Checkpoints: everything needed to rebuild the predictor, and to resume training.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts, so it
loads with ``torch.load(..., weights_only=True)``: loading never runs pickled code.
It carries the model's registry name and constructor arguments, the ImageSpec the
model was trained for, the target normalisation, and (for resuming) the epoch, step,
optimiser and schedule state, the RNG state and the metrics so far.  Files are
written to a temporary name beside the target and renamed (``os.replace``), so a
kill during a save leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec
from lidarodom.io_utils import atomic_path
from lidarodom.models import create_model
from lidarodom.models.locate import resolve_model_path
from lidarodom.models.stamp import written_by

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "build_model",
    "average_checkpoints",
]

CHECKPOINT_FORMAT = "lidarodom-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(LidarodomError, ValueError):
    """A file is not a readable lidarodom checkpoint of a supported version."""


@dataclass
class Checkpoint:
    """The content of one ``.pt`` file (SI units for the target normalisation)."""

    model_name: str
    model_kwargs: dict[str, Any]
    spec: dict[str, Any]
    target_mean: list[float]  # (speed m/s, yaw rate rad/s)
    target_std: list[float]
    model_state: dict[str, torch.Tensor]
    epoch: int = 0  # epochs completed
    step: int = 0  # optimiser steps completed
    optimizer_state: dict | None = None
    schedule_state: dict | None = None
    rng_state: dict | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    sensors: list[str] = field(default_factory=list)  # the training store's sensors ([] = not recorded)
    split: dict[str, Any] = field(default_factory=dict)  # the train/val/test split (lidarodom.training.split)
    # who wrote the file: {"lidarodom": version, "commit": git sha or None}; {} in files from before the stamp
    written_by: dict[str, Any] = field(default_factory=dict)

    @property
    def image_spec(self) -> ImageSpec:
        return ImageSpec(**self.spec)


def save_checkpoint(ckpt: Checkpoint, path: str | os.PathLike) -> Path:
    """Write ``ckpt`` atomically to ``path``, stamped with the writing lidarodom's version and commit.

    The stamp (``written_by``: ``{"lidarodom": "0.1.0", "commit": SHA}``, the commit None outside a
    git checkout) replaces the one ``ckpt`` carries: it says which code wrote this file.  ``ckpt``
    itself is left as it is.
    """
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **asdict(ckpt), "written_by": written_by()}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def load_checkpoint(path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read a checkpoint with ``weights_only=True`` (no arbitrary code runs); ``default`` = the bundled one."""
    try:
        path = resolve_model_path(path)
    except FileNotFoundError as exc:
        raise CheckpointError(str(exc)) from None
    if Path(path).is_dir():
        raise CheckpointError(f"{path}: is a folder; give the checkpoint file (e.g. RUN/best.pt)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except pickle.UnpicklingError as exc:
        # torch's message advises weights_only=False, i.e. running the file's code: never pass that on
        if "unsupported global" not in str(exc).lower():
            raise CheckpointError(f"{path}: not a checkpoint (corrupt, or not a PyTorch file)") from None
        raise CheckpointError(
            f"{path}: holds Python objects beyond plain data, which lidarodom does not load (that would "
            "run code from the file); use a checkpoint written by `lidarodom train`"
        ) from None
    except Exception as exc:  # corrupt file: say so, without torch's advice or its zip library's wording
        why = "cut off or corrupt: not a whole PyTorch file" if _is_zip_error(exc) else _first_line(exc)
        raise CheckpointError(f"{path}: not a readable checkpoint ({why}); write it again or use another") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a lidarodom checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')}, this lidarodom reads version {CHECKPOINT_VERSION}"
        )
    fields = {k: v for k, v in payload.items() if k not in ("format", "version")}
    fields["model_kwargs"] = _with_sigma_features(fields.get("model_kwargs"), fields.get("model_state"))
    try:
        ckpt = Checkpoint(**fields)
    except TypeError as exc:
        raise CheckpointError(f"{path}: unexpected checkpoint content ({exc})") from None
    _check_finite(ckpt.model_state, path)
    return ckpt


def _check_finite(state: Any, path) -> None:
    """CheckpointError naming the first weight tensor with NaN or inf values.

    torch checks no checksum of a tensor's bytes: a file damaged inside a weight loads, and
    its NaNs would only surface as NaN estimates (or a fine-tuning that trains nothing).
    """
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: unexpected checkpoint content (its model_state is not a dict of tensors)")
    for name, tensor in state.items():
        if isinstance(tensor, torch.Tensor) and tensor.is_floating_point():
            bad = int((~torch.isfinite(tensor)).sum())
            if bad:
                raise CheckpointError(
                    f"{path}: weight {name} is not finite ({bad} of {tensor.numel()} values NaN or inf): the file "
                    "is corrupt or its training diverged; use another checkpoint (e.g. the run's last.pt) or retrain"
                )


def _with_sigma_features(kwargs: Any, state: Any) -> Any:
    """A sigma head saved before the separate SigmaHead existed is the shared one (models/layers.py)."""
    if not (isinstance(kwargs, dict) and kwargs.get("sigma") and "sigma_features" not in kwargs):
        return kwargs
    if isinstance(state, dict) and any(str(k).startswith("sigma_head.") for k in state):
        return kwargs
    return {**kwargs, "sigma_features": "shared"}


def _is_zip_error(exc: Exception) -> bool:
    """torch's archive reader (miniz) failing: a file cut off or overwritten, whatever its message says."""
    text = str(exc)
    return "PytorchStreamReader" in text or "zip archive" in text or "miniz" in text


def _first_line(exc: Exception) -> str:
    """The exception's first line, without any advice to load unsafely."""
    lines = [ln for ln in str(exc).splitlines() if ln.strip() and "weights_only" not in ln and "unsafe" not in ln]
    return f"{type(exc).__name__}: {lines[0][:160]}" if lines else type(exc).__name__


def build_model(ckpt: Checkpoint, *, device: str | torch.device = "cpu") -> nn.Module:
    """The trained network of ``ckpt``, weights loaded, in eval mode."""
    model = create_model(ckpt.model_name, **ckpt.model_kwargs)
    model.load_state_dict(ckpt.model_state)
    return model.to(device).eval()


def average_checkpoints(paths: list[str | os.PathLike]) -> Checkpoint:
    """The uniform average of the weights of checkpoints of one model ("model soup").

    The checkpoints must share the model, its constructor arguments, the ImageSpec and
    the target normalisation (runs fine-tuned from one another do).  Floating-point
    tensors are averaged; integer ones (batch-norm counters) come from the first.  The
    result carries no training state: it is a model to evaluate, calibrate or package.
    """
    if len(paths) < 2:
        raise ValueError("averaging needs at least two checkpoints")
    ckpts = [load_checkpoint(p) for p in paths]
    first = ckpts[0]
    for path, ck in zip(paths[1:], ckpts[1:]):
        for name in ("model_name", "model_kwargs", "spec", "target_mean", "target_std"):
            if getattr(ck, name) != getattr(first, name):
                raise CheckpointError(
                    f"{path}: its {name} ({getattr(ck, name)}) differs from {paths[0]}'s ({getattr(first, name)}); "
                    "only checkpoints of one model and target normalisation can be averaged"
                )
        if ck.model_state.keys() != first.model_state.keys():
            raise CheckpointError(f"{path}: its weights are not those of {paths[0]}'s model")
    state = {}
    for key, tensor in first.model_state.items():
        if tensor.is_floating_point():
            state[key] = torch.stack([ck.model_state[key].to(torch.float64) for ck in ckpts]).mean(0).to(tensor.dtype)
        else:
            state[key] = tensor.clone()
    # Provenance: the sources by path (no single run it was initialised from), and every
    # drive any of them trained on, so that `calibrate` refuses those as it would for each.
    config = {**first.config, "model": {**first.config.get("model", {}), "init": None}} if first.config else {}
    train_keys = sorted({k for ck in ckpts for k in ck.split.get("train_keys", [])})
    return Checkpoint(
        model_name=first.model_name,
        model_kwargs=first.model_kwargs,
        spec=first.spec,
        target_mean=first.target_mean,
        target_std=first.target_std,
        model_state=state,
        metrics={"averaged_from": [str(p) for p in paths]},
        config=config,
        sensors=sorted({s for ck in ckpts for s in ck.sensors}),
        split={"kind": "averaged", "train_keys": train_keys} if train_keys else {},
    )
