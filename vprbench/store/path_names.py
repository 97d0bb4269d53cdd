"""Names that become paths: each is one safe path component, unique within its folder.

A run id, a dataset, a method and a condition name each become a folder or file name (``results/<run
id>/``, ``pr/<dataset>/<method>/<ref>__<query>__<matcher>.csv``, the cache's ``<dataset>-<fp>/``).
docs/architecture.md invariant 8: no such name may lead a file outside its folder or over another result. One
rule, checked before any work:

* a **component** holds only letters, digits, ``-``, ``_`` and ``.``, does not start with ``.``
  (so never ``.`` or ``..``, nor a hidden file) and has at most :data:`MAX_COMPONENT` characters.
  A run id must be one as given, in ASCII (:func:`check_run_id`); a dataset, method or condition
  name is written under its :func:`safe_name` (other characters become ``_``; letters of any
  script stay), which must be one (:func:`name_component`);
* the file names of one folder are **unique**, compared case-insensitively (macOS and Windows
  file systems do not tell ``A`` from ``a``): two conditions, or two pairs, that would share a
  file are refused with both names (:func:`check_unique`). Unique file names map back to exactly
  one name of the run (``run.json`` lists them), so they are reversible.

Cache keys go through :func:`cache_component`, which never fails: the cache can only change speed.
"""
from __future__ import annotations

import hashlib
from typing import Iterable

from vprbench.errors import ConfigError

#: A component's longest length in characters and in UTF-8 bytes (a pair's file name holds two
#: condition names and a suffix: 2 × 120 + 15 stays within the 255 bytes of common file systems).
MAX_COMPONENT = 100
MAX_COMPONENT_BYTES = 120
RUN_ID_HINT = "letters, digits, '-', '_' and '.', not starting with '.'"


def safe_name(name: str) -> str:
    """A dataset/method/condition name as a file name: every character other than letters, digits,
    ``-``, ``_`` and ``.`` becomes ``_`` (run files of earlier versions use the same mapping)."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name))


def component_problem(text: str, *, ascii_only: bool = True) -> str | None:
    """Why ``text`` is not one safe path component (``None`` if it is). ``ascii_only=False``
    admits letters and digits of any script (a condition folder may be called ``été``), within
    :data:`MAX_COMPONENT_BYTES` of UTF-8."""
    if not text:
        return "it is empty"
    allowed = (lambda ch: ch.isascii() and (ch.isalnum() or ch in "-_.")) if ascii_only else \
        (lambda ch: ch.isalnum() or ch in "-_.")
    bad = sorted({ch for ch in text if not allowed(ch)})
    if bad:
        return f"it holds {', '.join(repr(c) for c in bad[:5])}"
    if text.startswith("."):
        return "it starts with '.' (it would name a parent, the folder itself or a hidden file)"
    if len(text) > MAX_COMPONENT:
        return f"it has {len(text)} characters (at most {MAX_COMPONENT})"
    if len(text.encode("utf-8")) > MAX_COMPONENT_BYTES:
        return f"it has {len(text.encode('utf-8'))} bytes in UTF-8 (at most {MAX_COMPONENT_BYTES})"
    return None


def check_run_id(run_id: str) -> str:
    """``run_id`` if it is one safe path component, as given.

    Raises:
        ConfigError: ``../x``, ``/abs/path``, ``.``, a space… (names the id and the rule).
    """
    why = component_problem(str(run_id))
    if why:
        shown = str(run_id) if len(str(run_id)) <= 60 else str(run_id)[:57] + "…"
        raise ConfigError(f"--run-id {shown!r} is not a folder name: {why}; a run id is one folder under --out "
                          f"made of {RUN_ID_HINT}, e.g. --run-id spring-ablation-1")
    return str(run_id)


def name_component(name: str, what: str, fix: str) -> str:
    """The file name of a dataset/method/condition ``name`` (:func:`safe_name`), checked.

    Args:
        what: how the message names it, e.g. ``"dataset name"``; fix: how to change it.

    Raises:
        ConfigError: the file name is empty, dots only, hidden or too long.
    """
    component = safe_name(name)
    why = component_problem(component, ascii_only=False)
    if why:
        shown = str(name) if len(str(name)) <= 60 else str(name)[:57] + "…"
        raise ConfigError(f"{what} {shown!r} cannot be a file name ({why}); {fix}")
    return component


def check_unique(files: dict[str, Iterable[str]], what: str, fix: str) -> None:
    """Refuse two names that would share a file: ``files`` maps each name to the file names it
    writes; file names are compared case-insensitively.

    Raises:
        ConfigError: naming both names, the shared file and ``fix``.
    """
    owner: dict[str, tuple[str, str]] = {}
    for name, paths in files.items():
        for path in paths:
            key = path.casefold()
            if key in owner and owner[key][0] != name:
                other, first = owner[key]
                same = f"file {first}" if first == path else f"files {first} and {path} (equal but for case)"
                raise ConfigError(f"{what} {other!r} and {name!r} would write one file: {same}; {fix}")
            owner.setdefault(key, (name, path))


def cache_component(name: str) -> str:
    """A cache folder name for ``name``: the name itself where it is a safe component (so existing
    entries keep their keys), else its :func:`safe_name` cut to 48 characters plus a hash of the
    full name — never an error, never a path outside the cache."""
    text = str(name)
    if component_problem(text, ascii_only=False) is None:
        return text
    return safe_name(text).lstrip(".")[:48] + "~" + hashlib.sha256(text.encode()).hexdigest()[:10]
