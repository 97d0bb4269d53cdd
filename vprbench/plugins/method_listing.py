"""What ``vprbench list`` shows of the built-in methods, read from their modules' sources.

Every built-in method module declares, at its top, a literal
``VPRBENCH_METHODS = {name: {"summary": …, "learned": …, "weights": …}}``; :func:`scan_builtins`
reads those with :mod:`ast`, so listing the methods imports none of them (torch stays unloaded).
"""
from __future__ import annotations

import importlib.util
import re
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Builtin:
    """What ``vprbench list`` shows of a built-in method without importing it (torch stays unloaded).

    Read from the module's ``VPRBENCH_METHODS`` declaration without importing it (:func:`scan_builtins`).

    Attributes:
        module: the module that registers it (imported on first real use).
        doc: its ``summary``, the first line of the class docstring (a test keeps them equal).
        learned: whether it trains.
        weights: its default weight file relative to the torch hub folder, if it needs one (a tuple
            where it needs several, e.g. AnyLoc's backbone and vocabulary).
    """

    module: str
    doc: str
    learned: bool = False
    weights: str | tuple[str, ...] | None = None

    @property
    def weight_files(self) -> tuple[str, ...]:
        return (self.weights,) if isinstance(self.weights, str) else tuple(self.weights or ())


#: The package whose modules are the built-in methods; each declares what it registers in a
#: module-level ``VPRBENCH_METHODS = {name: {"summary": …, "learned": …, "weights": …}}``.
BUILTIN_PACKAGE = "vprbench.methods"
DECLARATION = "VPRBENCH_METHODS"


def _declarations(path: Path) -> dict | None:
    """The module's ``VPRBENCH_METHODS`` literal, read with :mod:`ast` (nothing is imported)."""
    import ast

    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except (OSError, SyntaxError, UnicodeDecodeError):
        return None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == DECLARATION for t in node.targets):
            return ast.literal_eval(node.value)
    return None


def scan_builtins() -> dict[str, Builtin]:
    """Every built-in method's :class:`Builtin`, from the declarations of the modules of
    :data:`BUILTIN_PACKAGE` (one level of sub-packages), in module-name order."""
    spec = importlib.util.find_spec(BUILTIN_PACKAGE)  # the package itself only (its __init__ is a docstring)
    folder = Path(next(iter(spec.submodule_search_locations)))
    out: dict[str, Builtin] = {}
    candidates = [*folder.glob("*.py"), *folder.glob("*/__init__.py")]
    for path in sorted(candidates, key=lambda p: p.relative_to(folder).as_posix()):
        rel = path.relative_to(folder).with_suffix("").parts
        rel = rel[:-1] if rel[-1] == "__init__" else rel
        if not rel:
            continue
        for name, entry in (_declarations(path) or {}).items():
            out[name] = Builtin(".".join((BUILTIN_PACKAGE, *rel)), entry["summary"], bool(entry.get("learned", False)),
                                entry.get("weights"))
    return out


_DECLARATION_BLOCK = re.compile(rb"\n(?:#:[^\n]*\n)*" + DECLARATION.encode() + rb" = \{\n(?:[ \t][^\n]*\n|\n)*\}\n")


def without_declaration(source: bytes) -> bytes:
    """A module's source less its ``VPRBENCH_METHODS`` block (and the ``#:`` comment above it):
    what the method's code identity hashes, so that editing what ``vprbench list`` shows keys no
    new descriptor cache and changes no ``inputs_fingerprint``."""
    return _DECLARATION_BLOCK.sub(b"", source, count=1)
