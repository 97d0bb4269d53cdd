"""The pages under experiments/ and the check that a recorded choice points at one of them.

A method records each default it chose by measuring as ``{"picked": …, "chosen_by": PATH#ANCHOR}``
(or ``{"schedule": {…}, "chosen_by": …}`` for a profile); :func:`assert_recorded` resolves the
path, finds the section the anchor names and requires it to spell every recorded value as
``name = value``, so the code and the experiment's README cannot disagree unnoticed.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from doc_blocks import ROOT


def experiment_pages() -> list[Path]:
    """experiments/README.md and every folder's README.md, in a stable order."""
    return sorted((ROOT / "experiments").rglob("*.md"))


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces → ``-``."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def section(chosen_by: str) -> str:
    """The text under the heading that ``experiments/…/README.md#anchor`` names, to the next heading."""
    path, _, anchor = chosen_by.partition("#")
    assert path.startswith("experiments/") and anchor, f"{chosen_by!r}: expected experiments/…/README.md#section"
    page = ROOT / path
    assert page.is_file(), f"{chosen_by!r}: {path} does not exist"
    parts = re.split(r"^#{1,6} (.+)$", page.read_text(), flags=re.M)
    found = {slug(parts[i]): parts[i + 1] for i in range(1, len(parts), 2)}
    assert anchor in found, f"{chosen_by!r}: no heading with anchor #{anchor} in {path} (has {sorted(found)})"
    return found[anchor]


def spell(value: Any) -> str:
    """How a README writes a recorded value: ``true``, ``0.001``, ``30``, ``gem``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def assert_recorded(choices: dict[str, Any]) -> int:
    """Every ``chosen_by`` in ``choices`` (nested) resolves, and its section names each value it
    sits beside as ``name = value``. Returns how many were checked."""
    checked = 0

    def walk(node: Any, key: str) -> None:
        nonlocal checked
        if not isinstance(node, dict):
            return
        if "chosen_by" in node:
            values = node.get("schedule", node.get("picked"))
            values = values if isinstance(values, dict) else {key: values}
            text = section(node["chosen_by"])
            missing = [f"{k} = {spell(v)}" for k, v in values.items() if f"{k} = {spell(v)}" not in text]
            assert missing == [], f"{node['chosen_by']} does not name {missing}"
            checked += 1
        for k, v in node.items():
            walk(v, k)

    walk(choices, "")
    return checked
