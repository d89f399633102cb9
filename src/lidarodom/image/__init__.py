"""The data image: a scan (N, >=3) -> float32 (rows, columns) of log-normalised ranges (docs/conventions.md).

- :mod:`.core`: :class:`ImageSpec`, :func:`make_image`, pairs and the mirror (pure numpy);
- :mod:`._kernel`: the compiled binning and filling; :mod:`._reference`: a plain-numpy
  reference that the tests hold the kernel to;
- :mod:`.plot`: the image as a figure (the paper's Figure 4; matplotlib, imported on use).
"""

from lidarodom.image.core import (
    PAPER_SPEC,
    SPECS,
    ImageSpec,
    check_points,
    field_of_view_mask,
    get_spec,
    list_specs,
    make_image,
    make_pair,
    mirror_image,
    row_point_counts,
)

__all__ = [
    "PAPER_SPEC",
    "SPECS",
    "ImageSpec",
    "check_points",
    "field_of_view_mask",
    "get_spec",
    "list_specs",
    "make_image",
    "make_pair",
    "mirror_image",
    "row_point_counts",
]
