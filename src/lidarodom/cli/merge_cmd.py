"""``lidarodom merge``: copy the sequences of several stores into one (one training set out of many)."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.data.build_options import BuildOptions, MergeOptions


@cli.app.command("merge")
@options_from(MergeOptions, short={"out": "-o"}, plain=("force",), last=True)
@options_from(BuildOptions, only=("mix_sensors",), plain=("mix_sensors",))
def merge_command(
    stores: list[Path] = typer.Argument(..., help="Stores to copy in order (made by `lidarodom build` or `simulate`)."),
    **options,
) -> None:
    """Copy every sequence of STORES into one store, so that one training run reads them all.

    Sequences keep their images, labels, roles and provenance; those already in --out
    are left as they are, so a repeated merge copies nothing twice.  All stores need the
    same image spec and image dtype.

    Example (the town's hour and the wide preset's roads in one training set):

        lidarodom merge paper.store wide.store --out town_and_roads.store --mix-sensors

    Only the suburb and the car park (drives 00 and 03) of two `scenes` simulations:

        lidarodom merge scenes1.store scenes2.store --out built_up.store --sequences 00,03
    """
    from lidarodom.data.merge import merge_stores, summary

    out, sequences = options["out"], options.pop("sequences")
    names = None if sequences is None else {n.strip() for n in sequences.split(",") if n.strip()}
    with cli.handle_errors():
        rows = merge_stores(stores, sequences=names, **options)
    cli.show(*summary(rows, out))
