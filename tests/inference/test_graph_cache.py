"""`live default`'s ONNX graph cache: the bundled model's graph goes to the user's cache folder, never the package."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra")


def _listing(folder: Path) -> dict[str, int]:
    """Every file in ``folder`` with its size: what a start must leave as it is."""
    return {p.name: p.stat().st_size for p in folder.iterdir() if p.is_file()}


def _graphs(package: Path) -> set[Path]:
    """Every ONNX graph anywhere in the package (the source files may change under a test: not these)."""
    return set(package.rglob("*.onnx"))


@pytest.mark.slow
def test_loading_the_bundled_model_with_int8_writes_its_graph_to_the_cache_folder_only(tmp_path, monkeypatch):
    """What `live default` does (session.load: Predictor.load("default", backend="onnx-int8", cache=True)),
    with the cache root (XDG_CACHE_HOME, what platformdirs reads) redirected to tmp_path."""
    from lidarodom.inference.graph_cache import cached_graph_path
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models.bundled import resolve_model_path

    cache_root = tmp_path / "cache"
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_root))
    bundled = Path(resolve_model_path("default"))
    package = Path(__import__("lidarodom").__file__).resolve().parent
    assert bundled.resolve().is_relative_to(package)  # the case at hand: a model inside the installed package
    before, graphs_before = _listing(bundled.parent), _graphs(package)

    first = Predictor.load("default", backend="onnx-int8", cache=True)
    graphs = cache_root / "lidarodom" / "graphs"
    assert first.cached_graph is not None and not first.cache_hit
    assert first.cached_graph.parent == graphs and first.cached_graph.is_file()
    assert first.cached_graph == cached_graph_path(bundled, "onnx-int8")
    assert [p.name for p in graphs.iterdir()] == [first.cached_graph.name]
    assert _listing(bundled.parent) == before and _graphs(package) == graphs_before  # nothing in the package

    second = Predictor.load("default", backend="onnx-int8", cache=True)  # the next start: from the cache
    assert second.cache_hit and second.cached_graph == first.cached_graph
    assert _listing(bundled.parent) == before and _graphs(package) == graphs_before
