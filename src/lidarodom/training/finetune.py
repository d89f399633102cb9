"""Fine-tuning (``model.init``, ``train --init``): the checkpoint a run starts from, and its network.

The network, its constructor arguments and its target normalisation come from the checkpoint.
A model name or constructor argument given with ``--init`` that contradicts the checkpoint is
refused: it used to be replaced silently, so ``--init default --model odonet`` trained a corrnet.
"""

from __future__ import annotations

from lidarodom.data.dataset import check_spec
from lidarodom.data.store import Store
from lidarodom.models.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from lidarodom.training.config import TrainConfig
from lidarodom.training.run_folder import TrainError

__all__ = ["init_checkpoint", "with_init_model"]


def init_checkpoint(cfg: TrainConfig, store: Store) -> Checkpoint | None:
    """The checkpoint a fine-tuning run starts from (``model.init``), checked against the store's spec
    and against the model the config names; None without ``model.init``."""
    if not cfg.model.init:
        return None
    try:
        init = load_checkpoint(cfg.model.init)  # refuses an unreadable file or non-finite weights, naming it
    except CheckpointError as exc:
        raise CheckpointError(f"--init (model.init): {exc}") from None
    _check_model(cfg, init)
    check_spec(init.image_spec, store, what=f"model.init {cfg.model.init}")
    return init


def _check_model(cfg: TrainConfig, init: Checkpoint) -> None:
    name, source = cfg.model.name, cfg.model.init
    if name is not None and name != init.model_name:
        raise TrainError(
            f"--model {name} (model.name) contradicts --init {source} (model.init), whose network is "
            f"{init.model_name}: leave --model out to fine-tune that {init.model_name}, or drop --init to "
            f"train {name} from scratch"
        )
    given = {k: v for k, v in cfg.model.kwargs.items() if k != "input_shape"}
    differ = sorted(k for k, v in given.items() if init.model_kwargs.get(k) != v)
    if differ:
        shown = ", ".join(f"model.kwargs.{k}={given[k]} (the checkpoint's: {init.model_kwargs.get(k)})" for k in differ)
        raise TrainError(
            f"{shown} contradicts --init {source} (model.init): a fine-tuned network keeps its constructor "
            "arguments; leave model.kwargs out, or drop --init to train a new network"
        )


def with_init_model(cfg: TrainConfig, init: Checkpoint | None) -> TrainConfig:
    """``cfg`` with the checkpoint's network and arguments (``input_shape`` comes from the store)."""
    if init is None:
        return cfg
    kwargs = {k: v for k, v in init.model_kwargs.items() if k != "input_shape"}
    return cfg.model_copy(update={"model": cfg.model.model_copy(update={"name": init.model_name, "kwargs": kwargs})})
