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
_STAGES = {"*": {"*": _NUM}}  # timings.stages[_cpu]: <dataset>/<method> or run → stage → seconds
#: The fields vprbench reads and the JSON type each must have, as a tree: an object's fields
#: (``"*"``: every key not named), ``[item]``: a list of ``item``, or a type (its content unchecked);
#: ``null`` is accepted for each (readers treat it as absent). Other fields are kept unchecked.
FIELDS = {
    "run_id": _TEXT, "status": _TEXT, "created": _TEXT, "finished": _TEXT, "command": _TEXT,
    "config_fingerprint": _TEXT, "git_commit": _TEXT, "fixture": _BOOL, "seed": _INT, "seeds": [_INT],
    "config": {"datasets": [_TEXT], "dataset_config": {"*": _OBJ}, "method_config": _OBJ, "data_root": _TEXT},
    "datasets": {"*": {"pairs": [[_TEXT]], "conditions": _LIST, "fingerprint": _TEXT, "soft_ground_truth": _TEXT,
                       "ground_truth": _OBJ, "recall_over": _TEXT, "frames": {"*": _INT},
                       "split": {"train_frames": _INT, "test_frames": _INT}}},
    "methods": {"*": {"config": _OBJ, "fingerprint": _TEXT, "learned": _BOOL, "label": _TEXT, "status": _TEXT,
                      "diagnostics": {"condition_probe": _NUM, "condition_probe_chance": _NUM,
                                      "condition_probe_reason": _TEXT}}},
    "scoring": {"matchers": [{"name": _TEXT, "title": _TEXT}],
                "metrics": [{"column": _TEXT, "label": _TEXT, "matchers": [_TEXT]}]},
    "inputs": {"*": {"dataset": _TEXT, "method": _TEXT}},
    "versions": _OBJ, "machine": _OBJ, "source": _OBJ, "protocol": {"*": _OBJ},
    "timings": {"total_seconds": _NUM, "stages": _STAGES, "stages_cpu": _STAGES, "stage_totals": {"*": _NUM},
                "stage_totals_cpu": {"*": _NUM}, "*": _OBJ},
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


def _wrong_field(value: Any, fields: Any = FIELDS, name: str = "") -> str | None:
    """``"<field> is <type>, not <type>"`` for the first field of ``value`` (parsed JSON at most
    :data:`MAX_DEPTH` deep) whose type is not the one ``fields`` (a tree of :data:`FIELDS`) gives."""
    want = fields if isinstance(fields, str) else _OBJ if isinstance(fields, dict) else _LIST
    if not _fits(value, want):
        return f"{name} is {_type_name(value)}, not {want}"
    if value is None or isinstance(fields, str):
        return None
    if isinstance(fields, dict):
        children = ((f"{name}.{k}" if name else k, v, fields.get(k, fields.get("*"))) for k, v in value.items())
    else:
        children = ((f"{name}[{i}]", v, fields[0]) for i, v in enumerate(value))
    for shown, child, below in children:
        wrong = None if below is None else _wrong_field(child, below, shown)
        if wrong:
            return wrong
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
