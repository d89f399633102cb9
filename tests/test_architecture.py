"""The layers of docs/architecture.md hold: no module imports from a layer above its own, and no import cycle.

The rules are read from the page itself (its table "| layer | may import | ... |" and its
"**core**" line), so the page is their one source.  Every way a module can reach another
counts: absolute and relative imports, at module level or inside functions,
``importlib.import_module("lidarodom....")``, and strings naming a lidarodom module (the
lazy exports of a package's ``__init__``, the sources registry's plug-ins), which the
page's third column allows by name only.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import lidarodom
import lidarodom.evaluation.metrics

PACKAGE = Path(lidarodom.__file__).parent
DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"
EVERYTHING = None  # a rule that allows every layer
MODULE_NAME = re.compile(r"lidarodom(\.\w+)+")


# -- the rules, from the page


def _names(cell: str) -> set[str] | None:
    """The layers a table cell names: `backticked` ones and the word core; None for 'everything'."""
    plain = re.sub(r"`[^`]*`", "", re.sub(r"\([^)]*\)", "", cell))  # outside backticks and remarks
    if re.search(r"\beverything\b", plain):
        return EVERYTHING
    names = set(re.findall(r"`([^`]+)`", re.sub(r"\([^)]*\)", "", cell)))
    return names | ({"core"} if re.search(r"\bcore\b", plain) else set())


def read_rules(text: str) -> tuple[set[str], dict[str, set[str] | None], dict[str, set[str] | None]]:
    """(core modules, layer -> what it may import, layer -> what it may name by string only) from the page."""
    core_line = next((line for line in text.splitlines() if line.startswith("**core** is ")), None)
    assert core_line, f"{DOC}: no line '**core** is ...' naming the core modules"
    core = set(re.findall(r"`([^`]+)`", core_line))
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if re.match(r"\|\s*layer\s*\|\s*may import\s*\|", line))
    imports: dict[str, set[str] | None] = {}
    by_name: dict[str, set[str] | None] = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        layers = _names(cells[0]) or set()
        for layer in core if layers == {"core"} else layers:
            imports[layer] = _names(cells[1])
            by_name[layer] = _names(cells[2]) if len(cells) > 2 and cells[2] else set()
    return core, imports, by_name


CORE, IMPORTS, BY_NAME = read_rules(DOC.read_text())


def _expand(names: set[str] | None) -> set[str] | None:
    return EVERYTHING if names is EVERYTHING else (names - {"core"}) | (CORE if "core" in names else set())


# -- the edges, from the source


def _layer(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return "lidarodom" if rel == Path("__init__.py") else rel.parts[0].removesuffix(".py")


def _module_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(("lidarodom", *parts)).removesuffix(".__init__")


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:]) if "." in name else Path()
    return (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file()


def _docstrings(tree: ast.AST) -> set[int]:
    kinds = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)
    return {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, kinds) and node.body and isinstance(node.body[0], ast.Expr)
    }


def _from_targets(node: ast.ImportFrom, path: Path) -> list[str]:
    if node.level:  # relative: from the module's own package upwards
        package = _module_of(path).split(".")
        package = package if path.name == "__init__.py" else package[:-1]
        base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    subs = [f"{base}.{alias.name}" for alias in node.names if _is_module(f"{base}.{alias.name}")]
    return [base, *subs]


def _import_module_target(node: ast.Call) -> str | None:
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
    if name != "import_module" or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
        return str(arg.values[0].value).rstrip(".")  # f"lidarodom.cli.{name}": its fixed part
    return None


def edges(path: Path, text: str | None = None) -> tuple[list[str], list[str]]:
    """(imported, named by string) lidarodom modules of ``path`` (its source ``text``): every import, at any depth."""
    tree = ast.parse(path.read_text() if text is None else text)
    docs, calls = _docstrings(tree), set()
    imported: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            imported += _from_targets(node, path)
        elif isinstance(node, ast.Call) and (target := _import_module_target(node)):
            imported.append(target)
            calls.add(id(node.args[0]))
    named = [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs | calls
        if MODULE_NAME.fullmatch(node.value) and _is_module(node.value)
    ]
    return [m for m in imported if m.startswith("lidarodom.")], named


def _allowed(layer: str, target: str, *, by_name: bool = False) -> bool:
    parts = target.split(".")[1:]  # lidarodom.evaluation.metrics -> evaluation, metrics
    if parts in ([], ["__version__"]) or parts[0] == layer:  # the package's version: no layer
        return True
    for rule in (IMPORTS[layer], BY_NAME[layer]) if by_name else (IMPORTS[layer],):
        allowed = _expand(rule)
        if allowed is EVERYTHING or parts[0] in allowed or ".".join(parts[:2]) in allowed:
            return True
    return False


def test_the_page_names_every_layer_and_the_new_ones():
    layers = {_layer(p) for p in PACKAGE.rglob("*.py")}
    assert layers <= set(IMPORTS), f"layers missing from the table of {DOC}: {layers - set(IMPORTS)}"
    assert {"errors", "_lazy", "image", "labels"} <= CORE and {"ros2", "__main__", "lidarodom"} <= set(IMPORTS)
    assert IMPORTS["ros2"] == IMPORTS["live"] and IMPORTS["cli"] is EVERYTHING


def test_no_module_imports_from_a_layer_above_its_own():
    violations = []
    for path in sorted(PACKAGE.rglob("*.py")):
        imported, named = edges(path)
        where, layer = path.relative_to(PACKAGE), _layer(path)
        violations += [f"{where} imports {t}" for t in imported if not _allowed(layer, t)]
        violations += [f"{where} names {t} by string" for t in named if not _allowed(layer, t, by_name=True)]
    assert not violations, "\n".join(violations)


def test_the_rule_catches_an_upward_import(tmp_path):
    assert not _allowed("data", "lidarodom.training.loop")
    assert not _allowed("training", "lidarodom.evaluation.run")
    assert _allowed("training", "lidarodom.evaluation.metrics")
    assert not _allowed("sources", "lidarodom.sim.to_store")  # imported: refused
    assert _allowed("sources", "lidarodom.sim.to_store", by_name=True)  # the registry's plug-in, by name
    assert not _allowed("sources", "lidarodom.sim.writer", by_name=True)
    assert not _allowed("ros2", "lidarodom.cli.common") and _allowed("ros2", "lidarodom.inference.predictor")


def test_every_kind_of_import_is_seen():
    source = (
        "from . import store\nfrom .store import open_store\nfrom ..training import loop\n"
        "import importlib\n\ndef f():\n    importlib.import_module('lidarodom.evaluation.run')\n"
        "    return {'x': 'lidarodom.live'}\n"
    )
    imported, named = edges(PACKAGE / "data" / "probe.py", source)  # as if it were lidarodom.data.probe
    assert {"lidarodom.data.store", "lidarodom.training.loop", "lidarodom.evaluation.run"} <= set(imported)
    assert named == ["lidarodom.live"]


# -- no import cycle (module-level imports: what runs when a module is imported)


def _module_level_imports(path: Path) -> list[str]:
    """The lidarodom modules imported when ``path`` is imported: not inside functions nor TYPE_CHECKING."""
    out: list[str] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                for orelse in child.orelse:
                    visit(ast.Module(body=[orelse], type_ignores=[]))
                continue
            if isinstance(child, ast.Import):
                out.extend(alias.name for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                out.extend(_from_targets(child, path))
            elif isinstance(child, ast.Call) and (target := _import_module_target(child)):
                out.append(target)
            visit(child)

    visit(ast.parse(path.read_text()))
    return [m for m in out if m.startswith("lidarodom.") and _is_module(m)]


def import_graph() -> dict[str, set[str]]:
    """Module -> the lidarodom modules it imports at module level (implicit parent packages aside)."""
    graph = {_module_of(p): set(_module_level_imports(p)) for p in PACKAGE.rglob("*.py")}
    if "lidarodom.cli" in graph:  # f"lidarodom.cli.{name}": every command module it registers
        graph["lidarodom.cli"] = {m for m in graph["lidarodom.cli"] if m != "lidarodom.cli"} | {
            m for m in graph if m.startswith("lidarodom.cli.") and m.endswith("_cmd")
        }
    return {m: {t for t in targets if t != m} for m, targets in graph.items()}


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(found)


def test_the_cycle_finder_finds_a_cycle_and_only_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert find_cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycle_between_modules():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles (module-level imports):\n" + "\n".join(" <-> ".join(c) for c in cycles)


#: pairs that once imported each other: now one direction at most, counting every import (function level,
#: TYPE_CHECKING) -- the checkpoint reader and the bundled model's module, the road builder and its scenery
NEVER_BACK = [
    ("models/bundled.py", "lidarodom.models.checkpoint"),
    ("models/checkpoint.py", "lidarodom.models.bundled"),
    ("sim/road_scenery.py", "lidarodom.sim.roads"),
    ("sim/road_like.py", "lidarodom.sim.roads"),
]


def test_the_pairs_that_were_cycles_do_not_import_back_in_any_form():
    for file, forbidden in NEVER_BACK:
        imported, _ = edges(PACKAGE / file)
        assert not any(m == forbidden or m.startswith(forbidden + ".") for m in imported), (file, forbidden)


def test_the_graph_holds_module_level_imports_only():
    graph = import_graph()
    assert "lidarodom.labels" in graph["lidarodom.sources.base"]
    assert "lidarodom.sources.streams" not in graph["lidarodom.sources.base"]  # under TYPE_CHECKING only
    assert "lidarodom.data.build" not in graph["lidarodom.sim.to_store"]  # inside a function only
    assert "lidarodom.data.store_target" in graph["lidarodom.sim.to_store"]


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
