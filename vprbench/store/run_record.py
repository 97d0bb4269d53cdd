"""Reading a run folder's ``run.json`` (``docs/results-format.md``) without believing it.

``run.json`` is a file a person can edit or a disk can damage. Every reader of it — the report
(:mod:`vprbench.store.run_reader`), the choice of the newest run, a resumed run
(:mod:`vprbench.engine.resume`) — goes through :func:`read_run_record`, which refuses in one line,
naming the file, a record that is not UTF-8, not JSON, nested deeper than :data:`MAX_DEPTH` levels,
not an object, or whose fields that vprbench reads hold the wrong JSON type (a ``datasets`` that is
a list, a ``created`` that is a number, a ``run_id`` that is no folder name). A learned method's
diagnostics (``training/…json``) are read the same way (:func:`read_diagnostics`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vprbench.errors import RunFolderError
from vprbench.store.path_names import component_problem

#: Deepest nesting of objects and lists accepted (a run writes about 6 levels; a method's
#: configuration may add a few).
MAX_DEPTH = 32
FIX = "the file was edited or damaged — rerun the run into a new folder"

_OBJ, _LIST, _TEXT, _BOOL, _INT, _NUM = "an object", "a list", "a string", "true or false", "an integer", "a number"
#: The fields vprbench reads, by path (``*``: every key or item), and the JSON type each must have;
#: ``null`` is accepted for each (readers treat it as absent). Other fields are kept unchecked.
FIELDS = {
    "run_id": _TEXT, "status": _TEXT, "created": _TEXT, "finished": _TEXT, "command": _TEXT,
    "config_fingerprint": _TEXT, "git_commit": _TEXT, "fixture": _BOOL, "seed": _INT, "seeds": _LIST, "seeds.*": _INT,
    "config": _OBJ, "config.datasets": _LIST, "config.datasets.*": _TEXT, "config.dataset_config": _OBJ,
    "config.dataset_config.*": _OBJ, "config.method_config": _OBJ, "config.data_root": _TEXT,
    "datasets": _OBJ, "datasets.*": _OBJ, "datasets.*.pairs": _LIST, "datasets.*.pairs.*": _LIST,
    "datasets.*.pairs.*.*": _TEXT, "datasets.*.conditions": _LIST, "datasets.*.fingerprint": _TEXT,
    "datasets.*.soft_ground_truth": _TEXT, "datasets.*.ground_truth": _OBJ, "datasets.*.recall_over": _TEXT,
    "methods": _OBJ, "methods.*": _OBJ, "methods.*.config": _OBJ, "methods.*.fingerprint": _TEXT,
    "methods.*.diagnostics": _OBJ, "methods.*.diagnostics.condition_probe": _NUM,
    "methods.*.diagnostics.condition_probe_chance": _NUM, "methods.*.diagnostics.condition_probe_reason": _TEXT,
    "methods.*.learned": _BOOL, "methods.*.label": _TEXT, "methods.*.status": _TEXT,
    "scoring": _OBJ, "scoring.matchers": _LIST, "scoring.matchers.*": _OBJ, "scoring.matchers.*.name": _TEXT,
    "scoring.matchers.*.title": _TEXT, "scoring.metrics": _LIST, "scoring.metrics.*": _OBJ,
    "scoring.metrics.*.column": _TEXT, "scoring.metrics.*.label": _TEXT, "scoring.metrics.*.matchers": _LIST,
    "scoring.metrics.*.matchers.*": _TEXT,
    "inputs": _OBJ, "inputs.*": _OBJ, "inputs.*.dataset": _TEXT, "inputs.*.method": _TEXT,
    "versions": _OBJ, "machine": _OBJ, "source": _OBJ,
    "timings": _OBJ, "timings.total_seconds": _NUM, "timings.*": _OBJ,
    **{f"timings.{k}.*": _OBJ for k in ("stages", "stages_cpu")},
    **{f"timings.{k}.*.*": _NUM for k in ("stages", "stages_cpu")},
    **{f"timings.{k}.*": _NUM for k in ("stage_totals", "stage_totals_cpu")},
}


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return _BOOL
    return {dict: _OBJ, list: _LIST, str: _TEXT, int: _INT, float: _NUM}.get(type(value), type(value).__name__)


def _fits(value: Any, want: str) -> bool:
    got = _type_name(value)
    return value is None or got == want or (want == _NUM and got == _INT)


def _depth(value: Any) -> int:
    """Nesting depth of parsed JSON (a scalar: 0), without recursion."""
    deepest, todo = 0, [(value, 0)]
    while todo:
        item, level = todo.pop()
        if isinstance(item, (dict, list)):
            level += 1
            deepest = max(deepest, level)
            todo.extend((v, level) for v in (item.values() if isinstance(item, dict) else item))
    return deepest


def _trie() -> dict:
    """:data:`FIELDS` as a tree of path segments: ``{"kids": {segment: node}, "want": type or None}``."""
    root: dict = {"kids": {}, "want": None}
    for key, want in FIELDS.items():
        node = root
        for part in key.split("."):
            node = node["kids"].setdefault(part, {"kids": {}, "want": None})
        node["want"] = want
    return root


_TRIE = _trie()


def _wrong_field(record: dict[str, Any]) -> str | None:
    """``"<field> is <type>, not <type>"`` for the first field of :data:`FIELDS` of the wrong type
    (the most specific pattern of a field applies: ``timings.stages.*`` before ``timings.*``)."""
    todo: list[tuple[Any, str, list[tuple[dict, int]]]] = [(record, "", [(_TRIE, 0)])]
    while todo:
        value, shown, nodes = todo.pop()
        items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
        for key, child in items:
            name = (f"{shown}.{key}" if shown else str(key)) if isinstance(value, dict) else f"{shown}[{key}]"
            below = [(n["kids"][k], stars + (k == "*")) for n, stars in nodes for k in dict.fromkeys((str(key), "*"))
                     if k in n["kids"]]
            typed = sorted((stars, n["want"]) for n, stars in below if n["want"])
            if typed and not _fits(child, typed[0][1]):
                return f"{name} is {_type_name(child)}, not {typed[0][1]}"
            if any(n["kids"] for n, _ in below):
                todo.append((child, name, below))
    return None


def parse_json_object(path: Path) -> dict[str, Any]:
    """``path`` parsed as one JSON object of UTF-8 text at most :data:`MAX_DEPTH` levels deep.

    Raises:
        RunFolderError: one line naming the file, what is wrong with it and the fix.
    """
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RunFolderError(f"{path} is not UTF-8 text (byte {exc.start} is {exc.object[exc.start:exc.start + 1]!r}); "
                             f"{FIX}") from None
    except OSError as exc:
        raise RunFolderError(f"cannot read {path} ({exc.strerror or type(exc).__name__}); {FIX}") from None
    try:
        record = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RunFolderError(f"{path} is not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); "
                             f"{FIX}") from None
    except RecursionError:
        raise RunFolderError(f"{path} nests objects or lists deeper than {MAX_DEPTH} levels; {FIX}") from None
    if not isinstance(record, dict):
        raise RunFolderError(f"{path} holds {_type_name(record)}, not an object; {FIX}")
    if _depth(record) > MAX_DEPTH:
        raise RunFolderError(f"{path} nests objects or lists deeper than {MAX_DEPTH} levels; {FIX}")
    return record


def parse_run_record(path: Path) -> dict[str, Any]:
    """``path`` (a ``run.json``) parsed and checked (see the module docstring).

    Raises:
        RunFolderError: one line naming the file, what is wrong with it and the fix.
    """
    record = parse_json_object(path)
    wrong = _wrong_field(record)
    if wrong:
        raise RunFolderError(f"{path}: {wrong}; {FIX}")
    run_id = record.get("run_id")
    if run_id and component_problem(run_id):
        raise RunFolderError(f"{path}: run_id {run_id[:60]!r} is not a folder name ({component_problem(run_id)}); {FIX}")
    return record


def read_diagnostics(path: Path) -> dict[str, Any]:
    """A learned method's ``training/…json`` (:func:`parse_json_object`; ``{}`` where there is none),
    its ``validation`` an object.

    Raises:
        RunFolderError: the file is damaged (one line naming it).
    """
    if not Path(path).is_file():
        return {}
    found = parse_json_object(path)
    if not _fits(found.get("validation"), _OBJ):
        raise RunFolderError(f"{path}: validation is {_type_name(found['validation'])}, not {_OBJ}; {FIX}")
    return found


def read_run_record(path: Path) -> dict[str, Any]:
    """:func:`parse_run_record` of ``path``, or ``{}`` where there is no such file."""
    return parse_run_record(path) if Path(path).is_file() else {}
