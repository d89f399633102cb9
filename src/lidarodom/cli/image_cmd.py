"""``lidarodom image``: render the data image of one scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

import lidarodom.cli.common as cli


@cli.app.command("image")
def image_command(
    scan: Path = typer.Argument(..., help="A scan: KITTI .bin, .npy (N, >=3) or .pcd."),
    out: Path = typer.Option(Path("image.png"), "--out", "-o", help="PNG (or PDF/SVG) to write."),
    spec: str = typer.Option("paper", help="Image spec: paper, vlp16_rows, full360, half_degree."),
    previous: Path = typer.Option(None, help="The scan at t-1, drawn below (the network's second channel)."),
    npy: Path = typer.Option(None, help="Also save the image array (float32) as .npy."),
    force: bool = cli.FORCE_OPTION,
) -> None:
    """Render a scan's data image like the paper's Figure 4 (both sectors, rows, columns, colour bar).

    Example:

        lidarodom image ../shared/data/real/kitti_odom_mini/dataset/sequences/05/velodyne/000001.bin --out image.png
    """
    cli.check_outputs(
        cli.OutputFile("--out", out, cli.FIGURE_SUFFIXES, "image.png"),
        cli.OutputFile("--npy", npy, cli.NPY_SUFFIXES, "image.npy"),
        force=force,
    )
    from lidarodom.image import get_spec, make_image
    from lidarodom.image.plot import image_line, plot_data_image
    from lidarodom.io_utils import atomic_path, save_figure
    from lidarodom.sources.scan_file import read_scan

    with cli.handle_errors():
        image_spec = get_spec(spec)
        points = read_scan(scan)
        image = make_image(points, spec=image_spec)
        prev_image = make_image(read_scan(previous), spec=image_spec) if previous else None
    fig = plot_data_image(image, spec=image_spec, title=f"{scan.name} (t)", previous=prev_image)
    written: list[Path] = []
    try:
        written.append(save_figure(fig, out))
        if npy:
            with atomic_path(npy, suffix=".npy") as tmp:
                np.save(tmp, image)
    except (OSError, ValueError) as exc:
        for path in written:  # a failed command leaves nothing behind
            path.unlink(missing_ok=True)
        raise cli.fail(f"could not write {npy if written else out}: {exc}") from None
    cli.show(image_line(out, points, image, image_spec))
