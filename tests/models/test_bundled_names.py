"""The bundled model's public names resolve after the split that broke its import cycle
(tests/test_architecture.py holds that the two modules never import each other)."""

from __future__ import annotations

from pathlib import Path


def test_the_public_names_of_the_bundled_module_still_resolve():
    from lidarodom.models import bundled
    from lidarodom.models.checkpoint import load_checkpoint

    assert bundled.resolve_model_path("default") == bundled.bundled_model_path()
    assert bundled.resolve_model_path("run/best.pt") == Path("run/best.pt")
    assert callable(bundled.package_checkpoint) and bundled.MAX_BUNDLED_BYTES == 10 * 1024 * 1024
    assert load_checkpoint("default").model_name == "corrnet"
