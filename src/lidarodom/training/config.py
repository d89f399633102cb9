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

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator

from lidarodom.inference.uncertainty import SIGMA_CALIBRATION_METHODS

__all__ = [
    "DataConfig",
    "ModelConfig",
    "OptimConfig",
    "RunConfig",
    "TrainConfig",
    "TrainShortcuts",
    "load_config",
    "parse_overrides",
    "parse_split",
    "RECIPES_DIR",
    "list_recipes",
    "recipe_path",
]

RECIPES_DIR = Path(__file__).resolve().parent / "recipes"
# inf and NaN are refused in every float field: `--set optim.lr=inf` passes `gt=0` otherwise, and trains
# a network of NaNs to "completed"
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


SPLIT_HELP = (
    "auto: by the store's roles when it has any (simulated drives), else 'time'; "
    "time: each sequence's transitions in time order, the first 1 - val_fraction - test_fraction train, "
    "then val_fraction validate and the last test_fraction test; "
    "seq:TRAIN/VAL[/TEST]: comma-separated sequence names, e.g. seq:01,02/05/07"
)


def parse_split(value: str) -> tuple[str, tuple[list[str], list[str], list[str]] | None]:
    """'auto' | 'time' | 'seq:A,B/C/D' -> (kind, (train, val, test) names or None); ValueError naming the flag."""
    if value in ("auto", "time", "roles"):
        return value, None
    if value.startswith("seq:"):
        parts = value[4:].split("/")
        if len(parts) not in (2, 3):
            raise ValueError(f"--split {value!r}: expected seq:TRAIN/VAL[/TEST], e.g. seq:01,02/05/07")
        names = [[n.strip() for n in p.split(",") if n.strip()] for p in parts] + ([[]] if len(parts) == 2 else [])
        if not names[0] or not names[1]:
            raise ValueError(f"--split {value!r}: needs at least one training and one validation sequence")
        seen = [n for p in names for n in p]
        dup = sorted({n for n in seen if seen.count(n) > 1})
        if dup:
            raise ValueError(f"--split {value!r}: sequence(s) {', '.join(dup)} in more than one part")
        return "seq", (names[0], names[1], names[2])
    raise ValueError(f"--split {value!r}: expected auto, time or seq:TRAIN/VAL[/TEST] (e.g. seq:01,02/05/07)")


class DataConfig(BaseModel):
    """Which pairs train, which validate, and the augmentations."""

    model_config = _STRICT
    split: str = Field("auto", description=SPLIT_HELP)
    test_fraction: float = Field(0.15, ge=0.0, lt=1.0, description="split 'time': share of each sequence tested")
    train_roles: list[str] | None = Field(["train"], description="sequence roles used for training; None = all")
    val_split: Literal["time", "sequence"] = Field(
        "time", description="time: the last val_fraction of each training sequence; sequence: val_sequences"
    )
    val_fraction: float = Field(0.15, gt=0.0, lt=1.0)
    val_sequences: list[str] = Field([], description="names of the validation sequences (val_split='sequence')")
    mirror: bool = Field(True, description="add the mirrored pair of every training pair (paper section III)")
    column_shift: int = Field(0, ge=0, description="random roll of each sector by up to this many columns")
    rotation_columns: int = Field(
        3, ge=0, description="synthesise extra yaw by shifting the image at t by up to this many columns (0 = off)"
    )
    rotation_prob: float = Field(0.5, ge=0, le=1, description="share of training pairs given extra yaw")
    stop_prob: float = Field(0.1, ge=0, le=1, description="share of training pairs turned into a standstill")
    stop_noise: float = Field(0.002, ge=0, description="noise added to the copied image of a standstill")
    reverse_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs played backwards")
    scale_prob: float = Field(0.7, ge=0, le=1, description="share of training pairs in a world scaled by s")
    scale_range: tuple[float, float] = Field((0.7, 1.4), description="s is log-uniform in this range")
    open_land_prob: float = Field(0.0, ge=0, le=1, description="share of training pairs with a block of open land")
    open_land_share: tuple[float, float] = Field((0.1, 0.5), description="the block's share of the columns")
    open_land_sensor: str = Field("vlp16", description="the sensor whose view of flat ground fills the block")
    batch_size: int = Field(128, gt=0, description="per process")
    eval_batch_size: int = Field(512, gt=0)


class ModelConfig(BaseModel):
    """A registered model (``lidarodom.models.list_models()``) and its constructor arguments."""

    model_config = ConfigDict(extra="forbid", protected_namespaces=(), allow_inf_nan=False)
    name: str | None = Field("odonet", description="None: the network of model.init")
    kwargs: dict[str, Any] = Field(
        {"width": 16, "fc": 512, "dropout": 0.3, "diff_channel": True, "extra_pool": True, "sigma": True},
        description="constructor arguments; input_shape comes from the store's spec",
    )
    init: str | None = Field(
        None,
        description="fine-tune: start from this checkpoint ('default' = the bundled model); its network, "
        "arguments and target normalisation replace name and kwargs (given with it, they must match it)",
    )

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        if self.name is None and not self.init:
            raise ValueError("model.name: give a network (odonet, corrnet, paper), or model.init to fine-tune one")
        if self.init and "kwargs" not in self.model_fields_set:
            self.kwargs = {}  # the defaults are another network's: the checkpoint's arguments rule
        if self.init and "name" not in self.model_fields_set:
            self.name = None  # the default name is another network's too: the checkpoint's network rules
        return self


class OptimConfig(BaseModel):
    """Optimiser, learning-rate schedule, loss and the training length."""

    model_config = _STRICT
    optimizer: Literal["adam", "adamw", "sgd"] = "adamw"
    lr: float = Field(2e-3, gt=0, description="peak learning rate (one-cycle) or the constant one")
    weight_decay: float = Field(1e-2, ge=0)
    schedule: Literal["constant", "onecycle", "cosine"] = "onecycle"
    warmup_fraction: float = Field(0.25, ge=0, lt=1, description="one-cycle: share of training spent warming up")
    final_lr_fraction: float = Field(1e-3, gt=0, description="lr at the end, as a fraction of the peak")
    epochs: int = Field(60, gt=0)
    time_budget_s: float | None = Field(
        None, gt=0, description="stop after this much training time; the schedule then runs on elapsed time"
    )
    loss: Literal["mse", "huber"] = "mse"
    sigma_weight: float = Field(
        1.0, ge=0, description="weight of the Gaussian NLL of a sigma head (model.kwargs.sigma) in the loss"
    )
    sigma_calibration: Literal[SIGMA_CALIBRATION_METHODS] = Field(
        "two_sigma",
        description="how the sigma head's factor is fitted on validation: the intervals' coverage, the 2-sigma "
        "share alone, or the likelihood (inference.uncertainty.fit_sigma_scale)",
    )
    target_weights: tuple[PositiveFloat, PositiveFloat] = Field(
        (1.0, 1.0),
        description="weights of speed and yaw rate in the point loss and the validation score (standardised units)",
    )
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
        parse_split(self.data.split)
        if self.data.val_fraction + self.data.test_fraction >= 0.9:
            raise ValueError("data.val_fraction + data.test_fraction must leave at least 10% to train")
        return self

    def with_overrides(self, **dotted: Any) -> TrainConfig:
        """A copy with ``{"optim.epochs": 3, "model.kwargs.width": 8}``-style overrides (None = keep).

        Changing ``model.name`` alone drops the old model's ``kwargs`` (another network's
        constructor arguments would not fit), unless ``model.kwargs`` is given too.  Setting
        ``model.init`` leaves the network to the checkpoint (name None, kwargs empty: the recipe's
        are placeholders); a ``model.name`` or ``model.kwargs`` given with it must match the
        checkpoint's (the trainer refuses a contradiction).
        """
        tree = self.model_dump()
        dotted = {k: v for k, v in dotted.items() if v is not None}
        if "model.init" in dotted:
            if "model.name" not in dotted:
                tree["model"]["name"] = None
            tree["model"]["kwargs"] = {}  # only those given with it are checked against the checkpoint
        elif dotted.get("model.name", tree["model"]["name"]) != tree["model"]["name"]:
            tree["model"]["kwargs"] = {}
        for key, value in dotted.items():
            *parents, leaf = key.split(".")
            node = tree
            for part in parents:
                if not isinstance(node.get(part), dict):
                    raise ValueError(f"unknown config key {key!r}")
                node = node[part]
            if not parents or (leaf not in node and parents != ["model", "kwargs"]):
                raise ValueError(f"unknown config key {key!r}")
            node[leaf] = value
        return TrainConfig(**tree)


class TrainShortcuts(BaseModel):
    """The ``lidarodom train`` options that are short for one recipe field each (None: the recipe's value)."""

    model_config = _STRICT
    model: str | None = Field(None, description="Model name (paper, odonet); short for --set model.name=NAME.")
    init: str | None = Field(
        None, description="Fine-tune from a checkpoint ('default' = the bundled model); --set model.init=..."
    )
    epochs: int | None = Field(
        None,
        description="Number of epochs; short for --set optim.epochs=N. With --resume: the run's new length in all.",
    )
    time_budget: float | None = Field(None, description="Stop after this many seconds of training (schedule fits it).")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="auto, cpu or cuda.")
    split: str | None = Field(
        None,
        description="Train/validation/test split: auto (roles if the store has them, else time), time (each sequence "
        "by time: 70/15/15 %), or seq:TRAIN/VAL/TEST (test optional), e.g. seq:01,02/05/07; overrides the recipe.",
    )

    def dotted(self) -> dict[str, Any]:
        """The recipe fields these set, for :meth:`TrainConfig.with_overrides`."""
        names = {"model": "model.name", "init": "model.init", "epochs": "optim.epochs", "device": "run.device"}
        names |= {"time_budget": "optim.time_budget_s", "split": "data.split"}
        return {names[key]: value for key, value in self.model_dump().items()}


def parse_overrides(assignments: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """``["optim.lr=1e-3", "model.name=paper", "data.scale_range=[0.8, 1.2]"]`` -> dotted overrides.

    Values are read as TOML (numbers, booleans, ``[lists]``, quoted strings); anything
    that is not valid TOML is taken as a plain string.
    """
    out: dict[str, Any] = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. optim.lr=1e-3")
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text.strip()
    return out


def list_recipes() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.toml"))


def recipe_path(name: str) -> Path:
    path = RECIPES_DIR / f"{name}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no recipe {name!r} in {RECIPES_DIR}; known: {', '.join(list_recipes())}")
    return path


def load_config(source: str | os.PathLike | None = None) -> TrainConfig:
    """A config from a recipe name (``paper``, ``default``), a .toml / .json file, or the defaults.

    A recipe holds only what it changes: every field it leaves out keeps its default (the
    pydantic models' defaults, which ``recipes/default.toml`` spells out), section by section.
    ``model.kwargs`` is the one value taken whole, never field by field: a recipe that names
    another network than the default's (``model.name``) without ``model.kwargs`` gets that
    network's own defaults (``{}``), not the default network's arguments.  Example:
    ``load_config("finetune").optim.lr == 2e-4`` while its ``data.mirror`` is the default's.
    """
    if source is None:
        return TrainConfig()
    path = Path(source)
    if not path.exists() and not path.suffix:
        path = recipe_path(str(source))
    text = path.read_text()
    tree = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    tree.setdefault("recipe", path.stem)
    model = tree.get("model")
    # another network's constructor arguments would not fit (as in TrainConfig.with_overrides)
    if isinstance(model, dict) and model.get("name", ModelConfig().name) != ModelConfig().name:
        tree["model"] = {**model, "kwargs": model.get("kwargs", {})}
    return TrainConfig(**tree)
