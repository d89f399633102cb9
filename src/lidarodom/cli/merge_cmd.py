"""``lidarodom merge``: copy the sequences of several stores into one (one training set out of many)."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.data.build_options import BuildOptions


@cli.app.command("merge")
@options_from(BuildOptions, only=("mix_sensors",), plain=("mix_sensors",))
def merge_command(
    stores: list[Path] = typer.Argument(
        ..., help="Stores to copy, in order (made by `lidarodom build` or `simulate`)."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The store to copy into (created, or appended to)."),
    force: bool = typer.Option(False, "--force", help="Write into a folder that is not a store."),
    sequences: str = typer.Option(
        None, "--sequences", help="Copy only the sequences of these names, comma-separated (e.g. 00,03)."
    ),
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
    from lidarodom.data.merge import merge_stores

    names = None if sequences is None else {n.strip() for n in sequences.split(",") if n.strip()}
    with cli.handle_errors():
        rows = merge_stores(stores, out, force=force, sequences=names, **options)
    table = ((r.source, r.name, r.role or "-", f"{r.n_frames:,}", r.status) for r in rows)
    headers = ("from", "sequence", "role", "frames", "status")
    cli.console.print(cli.summary_table(f"merged into {out}", headers, table, right=("frames",)))
    copied = sum(r.status == "copied" for r in rows)
    cli.console.print(f"{copied} sequence(s) copied, {len(rows) - copied} already in {out}")
