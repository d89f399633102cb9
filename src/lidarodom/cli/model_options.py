"""Typer options generated from a pydantic model: each option declared once, as the field it sets.

``@options_from(Model, ...)`` adds one option per field to the decorated command: ``--kebab-case``
(or the flag given), the field's default, its description as help, ``ge``/``le`` as the range (a
value outside it is a usage error, exit 2) and a bool as ``--x/--no-x`` unless a flag is given
(or it is ``plain``: ``--x`` alone).  :func:`build` makes the model of the values, a refusal exit 2.
The command receives the values as keyword arguments, or as one dict ``into`` a parameter.
"""

from __future__ import annotations

import functools
import inspect
import typing
from typing import Any, Literal, Optional

import annotated_types
import typer
from pydantic import BaseModel, ValidationError

import lidarodom.cli.common as cli


def options_from(
    model: type[BaseModel], *, only=(), exclude=(), flags=None, plain=(), short=None, envvar=None, into=None, last=False
):
    """The decorator (see the module docstring); ``flags``/``short``/``envvar``: per field name; ``plain``: the
    bool fields that are a plain ``--kebab-case`` flag (no ``--no-`` form); ``last``: these options after the
    command's own (the outermost ``options_from`` only)."""
    flags = {n: "--" + n.replace("_", "-") for n in plain} | (flags or {})
    short, envvar = short or {}, envvar or {}
    names = [n for n in only or model.model_fields if n not in exclude]
    generated = [_parameter(n, model.model_fields[n], flags.get(n), short.get(n), envvar.get(n)) for n in names]

    def decorate(func):
        hints = typing.get_type_hints(func)
        keep = [p for p in inspect.signature(func).parameters.values() if p.kind != p.VAR_KEYWORD and p.name != into]
        params = [p.replace(kind=p.KEYWORD_ONLY, annotation=hints.get(p.name, p.annotation)) for p in keep]

        @functools.wraps(func)
        def wrapper(**kwargs):
            fields = {n: kwargs.pop(n) for n in names}
            return func(**kwargs, **({into: fields} if into else fields))

        # the arguments, the options of the decorators below, these, then the command's own
        args = [p for p in params if isinstance(p.default, typer.models.ArgumentInfo)]
        below = [p for p in params if p.name in getattr(func, "generated_options", ())]
        own = [p for p in params if p not in args and p not in below]
        order = [*args, *below, *own, *generated] if last else [*args, *below, *generated, *own]
        wrapper.__signature__ = inspect.Signature(order, return_annotation=None)
        wrapper.generated_options = (*(p.name for p in below), *names)
        wrapper.__annotations__ = {p.name: p.annotation for p in wrapper.__signature__.parameters.values()}
        return wrapper

    return decorate


def flag_of(name: str, flags=None) -> str:
    """The command-line flag of field ``name``."""
    return (flags or {}).get(name) or "--" + name.replace("_", "-")


def build(model: type[BaseModel], flags=None, /, **values: Any):
    """``model(**values)``; a value the model refuses is a usage error (exit 2) naming its flag."""
    try:
        return model(**values)
    except ValidationError as exc:
        parts = []
        for error in exc.errors():
            flag = flag_of(str(error["loc"][0]), flags).split("/")[0] if error["loc"] else "options"
            parts.append(f"{flag}: {error['msg'].removeprefix('Value error, ')}")
        raise cli.fail("; ".join(parts), code=2) from None


def _parameter(name, field, flag, short, envvar) -> inspect.Parameter:
    annotation = _cli_type(field.annotation)
    kebab = name.replace("_", "-")
    decls = [flag or (f"--{kebab}/--no-{kebab}" if annotation is bool else f"--{kebab}"), *([short] if short else [])]
    bounds = {}
    for rule in field.metadata:
        if isinstance(rule, annotated_types.Ge):
            bounds["min"] = rule.ge
        elif isinstance(rule, annotated_types.Le):
            bounds["max"] = rule.le
    default = ... if field.is_required() else field.get_default(call_default_factory=True)
    help_text = (field.description or "").replace("[", "\\[")  # a unit such as [km/h] is not Rich markup
    option = typer.Option(default, *decls, envvar=envvar, help=help_text, **bounds)
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=annotation)


def _cli_type(annotation):
    """What typer parses a field as: a Literal as str, ``X | None`` as Optional[X]."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) is Literal:
        return str
    if len(args) == 1 and type(None) in typing.get_args(annotation):
        return Optional[_cli_type(args[0])]  # noqa: UP045 - typer reads typing.Optional
    return annotation
