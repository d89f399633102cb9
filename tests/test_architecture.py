"""The layers of docs/architecture.md hold: no module imports from a layer above its own."""

from __future__ import annotations

import ast
from pathlib import Path

import lidarodom
import lidarodom.evaluation.metrics

PACKAGE = Path(lidarodom.__file__).parent
CORE = {"image", "labels", "geometry", "sensors", "units", "io_utils", "optional", "_lazy"}
BELOW_EVALUATE = CORE | {"sources", "models", "data", "sim", "export", "inference"}
ALLOWED = {
    **{name: CORE for name in CORE},
    "sources": CORE,
    "models": CORE,
    "data": CORE | {"sources"},
    "sim": CORE | {"sources", "data"},
    "export": CORE | {"sources", "models", "data"},
    "inference": CORE | {"sources", "models", "data", "export"},
    "training": CORE | {"sources", "models", "data", "inference", "evaluation.metrics"},
    "evaluation": BELOW_EVALUATE,
    "live": BELOW_EVALUATE,
    "demo": BELOW_EVALUATE | {"training", "evaluation", "live"},
    "adapt": BELOW_EVALUATE | {"training", "evaluation"},
    "cli": None,  # the top: anything
    "__main__": {"cli"},
    "lidarodom": CORE,  # the package's __init__ names its lazy exports by string only
}


def _layer(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return "lidarodom" if rel == Path("__init__.py") else rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> list[str]:
    """Every lidarodom module ``path`` imports, at module level or inside functions."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "lidarodom":
                out += [f"lidarodom.{alias.name}" for alias in node.names]
            else:
                out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [alias.name for alias in node.names]
    return [name for name in out if name.startswith("lidarodom.")]


def _allowed(layer: str, target: str) -> bool:
    parts = target.split(".")[1:]  # lidarodom.evaluation.metrics -> evaluation, metrics
    if parts == ["__version__"]:  # the package's version (importlib.metadata): no layer
        return True
    allowed = ALLOWED[layer]
    if allowed is None or parts[0] == layer:
        return True
    return parts[0] in allowed or ".".join(parts[:2]) in allowed


def test_every_layer_of_the_package_is_in_the_table():
    layers = {_layer(p) for p in PACKAGE.rglob("*.py")}
    assert layers <= set(ALLOWED), f"layers missing from docs/architecture.md and this test: {layers - set(ALLOWED)}"


def test_no_module_imports_from_a_layer_above_its_own():
    violations = [
        f"{path.relative_to(PACKAGE)} imports {target}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for target in _imports(path)
        if not _allowed(_layer(path), target)
    ]
    assert not violations, "\n".join(violations)


def test_the_rule_catches_an_upward_import(tmp_path):
    assert not _allowed("data", "lidarodom.training.loop")
    assert not _allowed("training", "lidarodom.evaluation.run")
    assert _allowed("training", "lidarodom.evaluation.metrics")


def test_importing_the_package_stays_light():
    import subprocess
    import sys

    code = "import lidarodom, sys; print('torch' in sys.modules, 'numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
    from lidarodom import Predictor, evaluate, train  # the lazy names resolve

    assert callable(train) and callable(evaluate) and Predictor.__name__ == "Predictor"
    import lidarodom.evaluation.metrics  # importing the subpackage must not shadow the function

    assert callable(lidarodom.evaluate)
