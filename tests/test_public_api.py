"""The package's public names: ``help(lidarodom)`` is a short map that imports nothing, and every name resolves."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np
import pytest

import lidarodom

# help(lidarodom) was 1,864 lines (every export's class documented in full, pydantic's and torch's
# members with them) and imported torch; the map is under a hundred.
HELP_LINES_BOUND = 150

HELP = """
import pydoc, sys
import lidarodom
before = len(pydoc.render_doc(lidarodom, renderer=pydoc.plaintext).splitlines())
torch_after_help = "torch" in sys.modules
lidarodom.Predictor  # loaded: help stays the map all the same
after = len(pydoc.render_doc(lidarodom, renderer=pydoc.plaintext).splitlines())
print(before, after, torch_after_help)
"""


def test_help_is_a_short_map_and_imports_no_torch():
    out = subprocess.run([sys.executable, "-c", HELP], capture_output=True, text=True, check=True).stdout.split()
    before, after, torch_imported = int(out[0]), int(out[1]), out[2]
    assert before < HELP_LINES_BOUND and after == before
    assert torch_imported == "False"


def test_the_map_names_the_entry_points_and_the_layers():
    doc = lidarodom.__doc__
    for words in ("open_source", "Predictor.from_checkpoint", "build_store", "train(", "evaluate(", "lidarodom --help"):
        assert words in doc, words
    for layer in ("cli", "demo", "adapt", "evaluation", "live", "ros2", "training", "inference", "export", "sim"):
        assert f"``{layer}``" in doc, layer
    for name in lidarodom.__all__[1:]:  # every public name is on the map
        assert f"``{name}``" in doc, name


NEW_NAMES = {
    "MotionFilter": "lidarodom.inference.motion_filter",
    "filter_estimates": "lidarodom.inference.motion_filter",
    "FixedLagSmoother": "lidarodom.inference.motion_smoother",
    "smooth_estimates": "lidarodom.inference.motion_smoother",
    "Estimate": "lidarodom.inference.estimate",
    "McapEstimateWriter": "lidarodom.inference.ros_output",
}


def test_every_public_name_resolves_to_its_module_object():
    for name in lidarodom.__all__:
        assert getattr(lidarodom, name) is not None, name
    for name, module in NEW_NAMES.items():
        assert getattr(lidarodom, name) is getattr(importlib.import_module(module), name), name
    assert lidarodom.Estimate is importlib.import_module("lidarodom.inference").Estimate


def test_the_filter_through_the_public_names_gives_its_known_answer():
    # a constant signal measured without noise: the causal filter keeps it exactly
    t = np.arange(10) * 0.1
    estimates = np.tile([12.0, 0.1], (10, 1))
    out = lidarodom.filter_estimates(t, estimates, np.full((10, 2), 0.5))
    np.testing.assert_allclose(out, estimates, rtol=1e-9)
    smoothed = lidarodom.smooth_estimates(t, estimates, np.full((10, 2), 0.5))
    np.testing.assert_allclose(smoothed, estimates, rtol=1e-9)


def test_star_import_gives_the_public_names_dir_leaves_them_to_all():
    namespace: dict = {}
    exec("from lidarodom import *", namespace)
    assert set(NEW_NAMES) | {"Predictor", "open_source"} <= set(namespace)
    assert "Predictor" not in dir(lidarodom) and "Predictor" in lidarodom.__all__  # dir() is what help() walks
    with pytest.raises(AttributeError, match="module 'lidarodom' has no attribute 'no_such_name'"):
        lidarodom.no_such_name  # noqa: B018 - the attribute access is the test
