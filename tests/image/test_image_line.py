"""What ``lidarodom image`` says of the image it wrote: a known answer."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from lidarodom.image.plot import image_line


def test_the_image_line() -> None:
    image = np.array([[0.25, 1.0], [0.5, 1.0]], np.float32)
    line = image_line("i.png", np.zeros((1234, 3)), image, SimpleNamespace(name="paper"))
    assert line == (
        "wrote i.png  ·  1,234 points → image 2×2 (spec paper), 50% of pixels nearer than r_max, values 0.250…1.000"
    )
