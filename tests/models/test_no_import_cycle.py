"""The checkpoint reader and the bundled model's module do not import each other, in any form."""

from __future__ import annotations

import ast
from pathlib import Path

import lidarodom

PACKAGE = Path(lidarodom.__file__).parent


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports: module level, inside functions and under TYPE_CHECKING alike."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def test_bundled_and_checkpoint_do_not_import_each_other():
    assert "lidarodom.models.checkpoint" not in imported_modules(PACKAGE / "models" / "bundled.py")
    assert "lidarodom.models.bundled" not in imported_modules(PACKAGE / "models" / "checkpoint.py")


def test_the_public_names_of_the_bundled_module_still_resolve():
    from lidarodom.models import bundled
    from lidarodom.models.checkpoint import load_checkpoint

    assert bundled.resolve_model_path("default") == bundled.bundled_model_path()
    assert bundled.resolve_model_path("run/best.pt") == Path("run/best.pt")
    assert callable(bundled.package_checkpoint) and bundled.MAX_BUNDLED_BYTES == 10 * 1024 * 1024
    assert load_checkpoint("default").model_name == "corrnet"
