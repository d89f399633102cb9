"""Model registry: every network is created by name with JSON-able constructor arguments.

A checkpoint stores ``(name, kwargs)``, so :func:`create_model` alone rebuilds the
network from it.  Every model takes its input shape from an :class:`ImageSpec`-like
``input_shape`` (channels, rows, columns) argument, so other specs work unchanged.
"""

from __future__ import annotations

from collections.abc import Callable

import torch.nn as nn

from lidarodom.errors import LidarodomError
from lidarodom.models.corrnet import CorrNet
from lidarodom.models.layers import LocalResponseNorm
from lidarodom.models.odonet import OdoNet
from lidarodom.models.paper import PaperNet

__all__ = [
    "create_model",
    "list_models",
    "register_model",
    "model_summary",
    "PaperNet",
    "OdoNet",
    "CorrNet",
    "LocalResponseNorm",
    "ModelError",
]


class ModelError(LidarodomError, ValueError):
    """An unknown model name or invalid constructor arguments."""


_REGISTRY: dict[str, Callable[..., nn.Module]] = {}


def register_model(name: str, factory: Callable[..., nn.Module]) -> None:
    """Make ``factory(**kwargs)`` available as ``create_model(name, **kwargs)``."""
    _REGISTRY[name] = factory


def list_models() -> list[str]:
    return sorted(_REGISTRY)


def create_model(name: str, **kwargs) -> nn.Module:
    """Instantiate the registered model ``name``; unknown names and arguments raise :class:`ModelError`."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ModelError(f"unknown model {name!r}; known: {', '.join(list_models())}") from None
    bad = sorted(k for k, v in kwargs.items() if isinstance(v, int) and not isinstance(v, bool) and v < 0)
    if bad:  # torch's own wording would be "Trying to create tensor with negative dimension"
        given = ", ".join(f"{k}={kwargs[k]}" for k in bad)
        raise ModelError(f"model {name!r}: model.kwargs {given}: a width or size must be a positive whole number")
    try:
        return factory(**kwargs)
    except (TypeError, ValueError) as exc:  # an unexpected keyword argument, or the network's own check
        raise ModelError(f"model {name!r}: {exc}") from None
    except RuntimeError:  # a size torch cannot make (zero): not torch's wording
        given = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "the defaults"
        raise ModelError(
            f"model {name!r} cannot be built from model.kwargs {given}: every width and size must be a positive "
            "whole number"
        ) from None


def model_summary(model: nn.Module) -> dict:
    """Parameter count and class name, for logs and reports."""
    return {
        "class": type(model).__name__,
        "parameters": sum(p.numel() for p in model.parameters()),
        "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
    }


register_model("paper", PaperNet)
register_model("odonet", OdoNet)
register_model("corrnet", CorrNet)
