"""Training configuration: one pydantic model per concern, all with working defaults.

A recipe file (TOML or JSON, ``recipes/``) holds any subset of the four sections
``data``, ``model``, ``optim`` and ``run``; unknown keys are errors, so a typo never
silently falls back to a default.  The defaults are the ``default`` recipe.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "DataConfig",
    "ModelConfig",
    "OptimConfig",
    "RunConfig",
    "TrainConfig",
    "load_config",
    "RECIPES_DIR",
    "list_recipes",
    "recipe_path",
]

RECIPES_DIR = Path(__file__).resolve().parent / "recipes"
_STRICT = ConfigDict(extra="forbid")


class DataConfig(BaseModel):
    """Which pairs train, which validate, and the augmentations."""

    model_config = _STRICT
    train_roles: list[str] | None = Field(["train"], description="sequence roles used for training; None = all")
    val_split: Literal["time", "sequence"] = Field(
        "time", description="time: the last val_fraction of each training sequence; sequence: val_sequences"
    )
    val_fraction: float = Field(0.15, gt=0.0, lt=1.0)
    val_sequences: list[str] = Field([], description="names of the validation sequences (val_split='sequence')")
    mirror: bool = Field(True, description="add the mirrored pair of every training pair (paper section III)")
    column_shift: int = Field(0, ge=0, description="random roll of each sector by up to this many columns")
    rotation_columns: int = Field(
        0, ge=0, description="synthesise extra yaw by shifting the image at t by up to this many columns (0 = off)"
    )
    rotation_prob: float = Field(0.5, ge=0, le=1, description="share of training pairs given extra yaw")
    stop_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs turned into a standstill")
    stop_noise: float = Field(0.002, ge=0, description="noise added to the copied image of a standstill")
    reverse_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs played backwards")
    scale_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs in a world scaled by s")
    scale_range: tuple[float, float] = Field((0.7, 1.4), description="s is log-uniform in this range")
    open_land_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs with a block of open land")
    open_land_share: tuple[float, float] = Field((0.1, 0.5), description="the block's share of the columns")
    open_land_sensor: str = Field("vlp16", description="the sensor whose view of flat ground fills the block")
    batch_size: int = Field(128, gt=0, description="per process")
    eval_batch_size: int = Field(512, gt=0)


class ModelConfig(BaseModel):
    """A registered model (``lidarodom.models.list_models()``) and its constructor arguments."""

    model_config = ConfigDict(extra="forbid", protected_namespaces=())
    name: str = "odonet"
    kwargs: dict[str, Any] = Field({}, description="constructor arguments; input_shape comes from the store's spec")


class OptimConfig(BaseModel):
    """Optimiser, learning-rate schedule, loss and the training length."""

    model_config = _STRICT
    optimizer: Literal["adam", "adamw", "sgd"] = "adamw"
    lr: float = Field(2e-3, gt=0, description="peak learning rate (one-cycle) or the constant one")
    weight_decay: float = Field(1e-2, ge=0)
    schedule: Literal["constant", "onecycle", "cosine"] = "onecycle"
    warmup_fraction: float = Field(0.25, ge=0, lt=1, description="one-cycle: share of training spent warming up")
    final_lr_fraction: float = Field(1e-3, gt=0, description="lr at the end, as a fraction of the peak")
    epochs: int = Field(10, gt=0)
    time_budget_s: float | None = Field(
        None, gt=0, description="stop after this much training time; the schedule then runs on elapsed time"
    )
    loss: Literal["mse", "huber"] = "mse"
    standardise_targets: bool = Field(True, description="train on (y - mean) / std of the training labels")
    grad_clip: float = Field(5.0, ge=0, description="max gradient norm; 0 = no clipping")


class RunConfig(BaseModel):
    """Where and how the run executes."""

    model_config = _STRICT
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Literal["auto", "fp32", "bf16", "fp16"] = Field(
        "auto",
        description="auto: fp16 AMP on CUDA, bf16 autocast on CPUs with AVX-512 BF16 or AMX "
        "(unless LIDARODOM_DISABLE_BF16 is set), else fp32",
    )
    channels_last: Literal["auto", "on", "off"] = Field("auto", description="auto: on (CUDA and CPU, any precision)")
    threads: int | None = Field(None, gt=0, description="torch intra-op threads; None = cores / local processes")
    eval_mirror: bool = Field(True, description="validate with test-time mirror averaging")
    tensorboard: bool = Field(False, description="also log to RUN/tensorboard (skipped if not installed)")
    stop_after_epochs: int | None = Field(
        None, gt=0, description="end this invocation after so many epochs (the run stays resumable)"
    )


class TrainConfig(BaseModel):
    """The whole, resolved configuration; saved as RUN/config.json."""

    model_config = _STRICT
    recipe: str = "default"
    data: DataConfig = DataConfig()
    model: ModelConfig = ModelConfig()
    optim: OptimConfig = OptimConfig()
    run: RunConfig = RunConfig()

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.data.val_split == "sequence" and not self.data.val_sequences:
            raise ValueError("data.val_split = 'sequence' needs data.val_sequences")
        return self

    def with_overrides(self, **dotted: Any) -> TrainConfig:
        """A copy with ``{"optim.epochs": 3, "model.name": "paper"}``-style overrides (None = keep)."""
        tree = self.model_dump()
        for key, value in dotted.items():
            if value is None:
                continue
            section, _, field = key.partition(".")
            if section not in tree or not field:
                raise ValueError(f"unknown config key {key!r}")
            tree[section][field] = value
        return TrainConfig(**tree)


def list_recipes() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.toml"))


def recipe_path(name: str) -> Path:
    path = RECIPES_DIR / f"{name}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no recipe {name!r} in {RECIPES_DIR}; known: {', '.join(list_recipes())}")
    return path


def load_config(source: str | os.PathLike | None = None) -> TrainConfig:
    """A config from a recipe name (``paper``, ``default``), a .toml / .json file, or the defaults."""
    if source is None:
        return TrainConfig()
    path = Path(source)
    if not path.exists() and not path.suffix:
        path = recipe_path(str(source))
    text = path.read_text()
    tree = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    tree.setdefault("recipe", path.stem)
    return TrainConfig(**tree)
