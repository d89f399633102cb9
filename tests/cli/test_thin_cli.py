"""The command line stays thin: logic lives in the library, each command only parses, calls and prints."""

from __future__ import annotations

import ast
from pathlib import Path

import lidarodom.cli

CLI = Path(lidarodom.cli.__file__).parent
MAX_BODY_LINES = 40  # a function's statements, signature and docstring aside
# the whole cli/ folder: a ratchet at today's size (1,299 lines for 16 commands), so it cannot grow back;
# what is left is option help, worked examples and the conventions module
MAX_CLI_LINES = 1300


def body_lines(func: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of ``func``'s statements, from the first after its docstring to the end of the last."""
    body = func.body
    first = body[0] if body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        body = body[1:]
    if not body:
        return 0
    return body[-1].end_lineno - body[0].lineno + 1


def function_bodies() -> dict[str, int]:
    sizes = {}
    for path in sorted(CLI.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                sizes[f"{path.name}:{node.lineno} {node.name}"] = body_lines(node)
    return sizes


def test_body_lines_counts_statements_without_signature_or_docstring() -> None:
    source = (
        'def f(\n    a,\n    b,\n):\n    """Doc.\n\n    More.\n    """\n'  # signature and docstring: not counted
        "    x = 1\n\n    return (\n        x\n    )\n"
    )
    (func,) = ast.parse(source).body
    assert body_lines(func) == 5  # "x = 1" to the closing parenthesis, the blank line included


def test_no_cli_function_body_over_the_limit() -> None:
    long = {name: n for name, n in function_bodies().items() if n > MAX_BODY_LINES}
    assert not long, f"CLI functions over {MAX_BODY_LINES} lines of body (move the logic into the library): {long}"


def test_cli_folder_stays_small() -> None:
    total = sum(len(p.read_text(encoding="utf-8").splitlines()) for p in CLI.glob("*.py"))
    assert total < MAX_CLI_LINES, f"src/lidarodom/cli/ has {total} lines (limit {MAX_CLI_LINES})"
