"""The layout is the architecture: rooms by layer, imports only downward, every module documented.

``vprbench/`` is split into rooms (``docs/architecture.md``). A module may import its own room and
the rooms below it, never one above; the built-in methods and datasets build on the plugin room and
are reached from the core only by name (the registries), never by an import. Imports under
``if TYPE_CHECKING:`` are annotations only and do not count.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Rank of each room, bottom first. A module may import ranks <= its own.
RANKS = {
    "foundation": 0,  # vprbench.errors, vprbench.params, vprbench.progress, vprbench.stages, vprbench._version
    "scoring": 1,
    "store": 2,
    "plugins": 3,
    "engine": 4,
    "report": 5,
    "top": 6,  # vprbench (the package namespace), vprbench.cli, vprbench.api, vprbench.testing
    "builtins": 7,  # vprbench.methods, vprbench.datasets: above the core, reached only by name
}
FOUNDATION = {"vprbench.errors", "vprbench.params", "vprbench.progress", "vprbench.stages", "vprbench._version",
              "vprbench.worker_processes"}
TOP = {"vprbench", "vprbench.cli", "vprbench.api", "vprbench.testing"}
#: What the built-in methods and datasets may import from the core (the plugin author's view).
BUILTINS_MAY_IMPORT = {"foundation", "scoring", "store", "plugins"}
#: What the report may import: it reads run files only (docs/architecture.md invariant 6), so neither
#: the registries that open datasets and build methods nor the engine that runs them.
REPORT_MAY_IMPORT = {"foundation", "scoring", "store", "report"}


def room(module: str) -> str | None:
    """The room of a dotted module name inside vprbench, or None outside the package."""
    parts = module.split(".")
    if parts[0] != "vprbench":
        return None
    if module in FOUNDATION:
        return "foundation"
    if module in TOP:
        return "top"
    if len(parts) > 1 and parts[1] in ("scoring", "store", "plugins", "engine", "report"):
        return parts[1]
    if len(parts) > 1 and parts[1] in ("methods", "datasets"):
        return "builtins"
    raise AssertionError(f"{module} is in no room: put it in one (and in docs/architecture.md)")


def module_files(root: Path) -> dict[str, Path]:
    """Dotted module name → file, for vprbench/ and the built-ins mapped into its namespace."""
    out = {}
    for base, prefix in ((root / "vprbench", "vprbench"), (root / "methods", "vprbench.methods"),
                         (root / "datasets", "vprbench.datasets")):
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("").parts
            rel = rel[:-1] if rel[-1] == "__init__" else rel
            out[".".join((prefix, *rel))] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, imported module) for every import the module runs, resolved to dotted names."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found: list[tuple[int, str]] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from vprbench.store import run_format`` imports the submodule itself
            found.extend((node.lineno, f"{target}.{alias.name}") for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` (a module or ``module.attribute``) lies in."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def violations(root: Path) -> list[str]:
    """Every import that runs from a room up to a higher one (or from the core into a built-in)."""
    known = module_files(root)
    problems = []
    for module, path in known.items():
        src = room(module)
        for line, name in imports_of(module, path):
            if not name.startswith("vprbench"):
                continue
            target = _resolve(name, known)
            if target is None:
                problems.append(f"{path.relative_to(root)}:{line} imports {name}, which does not exist")
                continue
            dst = room(target)
            if src == "builtins":
                ok = dst in BUILTINS_MAY_IMPORT or target.split(".")[1] == module.split(".")[1]
            elif src == "report":
                ok = dst in REPORT_MAY_IMPORT
            else:
                ok = RANKS[dst] <= RANKS[src]
            if not ok:
                problems.append(f"{path.relative_to(root)}:{line}: {module} ({src}) imports {target} ({dst})")
    return problems


def test_imports_run_only_downward():
    assert violations(ROOT) == []


def test_a_lower_room_importing_a_higher_one_is_caught(tmp_path):
    """The check itself can fail: a copy of the tree with one upward import is reported."""
    for sub in ("vprbench", "methods", "datasets"):
        for path in (ROOT / sub).rglob("*.py"):
            dst = tmp_path / path.relative_to(ROOT)
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_text(path.read_text())
    metrics = tmp_path / "vprbench" / "scoring" / "metrics.py"
    metrics.write_text(metrics.read_text() + "\nfrom vprbench.engine.runner import run  # upward\n")
    seqslam = tmp_path / "vprbench" / "plugins" / "method.py"
    seqslam.write_text(seqslam.read_text() + "\nimport vprbench.methods.seqslam_sad  # core into a built-in\n")
    found = violations(tmp_path)
    assert len(found) == 2, found
    assert "vprbench.scoring.metrics (scoring) imports vprbench.engine.runner (engine)" in found[0] + found[1]
    assert any("vprbench.methods.seqslam_sad (builtins)" in f for f in found)


def test_a_report_module_that_opens_datasets_is_caught(tmp_path):
    """The report reads run files only: an import of the dataset registry (even inside a function)
    or of a built-in dataset is reported."""
    for sub in ("vprbench", "methods", "datasets"):
        for path in (ROOT / sub).rglob("*.py"):
            dst = tmp_path / path.relative_to(ROOT)
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_text(path.read_text())
    examples = tmp_path / "vprbench" / "report" / "examples.py"
    examples.write_text(examples.read_text() + "\ndef _open():\n    from vprbench.plugins.dataset_registry import "
                        "get_dataset\n    import vprbench.datasets.base\n")
    found = violations(tmp_path)
    assert len(found) == 2, found
    assert "vprbench.report.examples (report) imports vprbench.plugins.dataset_registry (plugins)" in found[0]
    assert "vprbench.report.examples (report) imports vprbench.datasets.base (builtins)" in found[1]


def test_type_checking_imports_do_not_count(tmp_path):
    mod = tmp_path / "vprbench" / "scoring" / "x.py"
    mod.parent.mkdir(parents=True)
    mod.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from vprbench.engine.runner import run\n"
                   "else:\n    from vprbench.errors import ConfigError\n")
    assert [n for _, n in imports_of("vprbench.scoring.x", mod)] == ["typing.TYPE_CHECKING", "vprbench.errors.ConfigError"]


def test_every_module_is_in_a_room_and_in_the_architecture_page():
    """docs/architecture.md lists every module of vprbench/ (a new module must be placed there)."""
    page = (ROOT / "docs" / "architecture.md").read_text()
    listed = set(re.findall(r"`(vprbench(?:\.\w+)+|vprbench)`", page))
    missing = []
    for module in module_files(ROOT):
        room(module)  # raises for a module outside every room
        if room(module) != "builtins" and module not in listed:
            missing.append(module)
    assert missing == [], f"add to docs/architecture.md: {missing}"


@pytest.mark.parametrize("name", ["__init__", "scoring", "store", "plugins", "engine", "report"])
def test_every_room_says_what_it_holds_and_may_import(name):
    init = ROOT / "vprbench" / ("__init__.py" if name == "__init__" else f"{name}/__init__.py")
    doc = ast.get_docstring(ast.parse(init.read_text())) or ""
    assert len(doc) > 200, f"{init}: a paragraph on what lives here"
    if name != "__init__":
        assert "May import" in doc, f"{init}: say what the room may import"


def test_no_module_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in module_files(ROOT).values()
            if (n := len(p.read_text().splitlines())) > 400}
    assert long == {}
