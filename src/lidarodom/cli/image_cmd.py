"""``lidarodom image``: render the data image of one scan."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.image.options import ImageOptions


@cli.app.command("image")
@options_from(ImageOptions, short={"out": "-o"}, plain=("force",))
def image_command(
    scan: Path = typer.Argument(..., help="A scan: KITTI .bin, .npy (N, >=3) or .pcd."),
    **o,
) -> None:
    """Render a scan's data image like the paper's Figure 4 (both sectors, rows, columns, colour bar).

    Example:

        lidarodom image ../shared/data/real/kitti_odom_mini/dataset/sequences/05/velodyne/000001.bin --out image.png
    """
    cli.check_outputs(
        cli.OutputFile("--out", o["out"], cli.Suffixes.FIGURE, "image.png"),
        cli.OutputFile("--npy", o["npy"], cli.Suffixes.NPY, "image.npy"),
        force=o["force"],
    )
    from lidarodom.image import get_spec, make_image
    from lidarodom.image.plot import image_line, plot_data_image, write_image_files
    from lidarodom.sources.scan_file import read_scan

    with cli.handle_errors():
        image_spec = get_spec(o["spec"])
        points = read_scan(scan)
        image = make_image(points, spec=image_spec)
        prev_image = make_image(read_scan(o["previous"]), spec=image_spec) if o["previous"] else None
    fig = plot_data_image(image, spec=image_spec, title=f"{scan.name} (t)", previous=prev_image)
    with cli.handle_errors():
        write_image_files(fig, o["out"], image, o["npy"])
    cli.show(image_line(o["out"], points, image, image_spec))
