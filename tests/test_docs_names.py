"""README.md, docs/ and experiments/ name only code that exists: every repository path and every dotted
``vprbench.…`` name they mention resolves, so a page cannot go on pointing at a module that moved.

Skipped on purpose: paths under ``results/`` (run outputs a user's run creates), templates (``<…>``,
``{…}``, ``*``), and a peer's file, written after its repository (``owner/Repo `path` ``) or with
its commit (``path` @ `abc1234``).
"""
from __future__ import annotations

import importlib
import importlib.util
import re

import pytest
from doc_blocks import ROOT, doc_pages
from experiment_pages import experiment_pages

ROOMS = ("vprbench", "methods", "datasets", "tests", "examples", "experiments", "docs", ".ci")
PATH = re.compile(r"(?<![\w./:-])((?:%s)/[\w./-]*[\w/])" % "|".join(re.escape(r) for r in ROOMS))
DOTTED = re.compile(r"(?<![\w./])(vprbench(?:\.[A-Za-z_]\w*)+)")
PEER_BEFORE = re.compile(r"[\w-]+/[\w.-]+ `$")      # MubarizZaffar/VPR-Bench `datasets/…`
PEER_AFTER = re.compile(r"^`? @ `[0-9a-f]{7,40}")  # `datasets/…` @ `77ad30f`


def mentioned_paths(text: str) -> list[str]:
    """Repository paths a page names, peers' files and templates left out."""
    out = []
    for m in PATH.finditer(text):
        path = m.group(1).rstrip("./")
        if any(c in path for c in "<{*") or PEER_BEFORE.search(text[max(0, m.start() - 60):m.start()]):
            continue
        if PEER_AFTER.match(text[m.end():m.end() + 60]):
            continue
        out.append(path)
    return out


def resolves(name: str) -> bool:
    """``vprbench.a.b.c`` is a module, or an attribute chain on the longest importable module."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        module = ".".join(parts[:i])
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if found:
            obj = importlib.import_module(module)
            for attr in parts[i:]:
                if not hasattr(obj, attr):
                    return False
                obj = getattr(obj, attr)
            return True
    return False


def test_the_rules_catch_a_moved_module():
    """The check can fail: names of the old flat layout are caught, a peer's file is not."""
    assert mentioned_paths("see `vprbench/evaluate.py` and `vprbench/scoring/cell.py`") == [
        "vprbench/evaluate.py", "vprbench/scoring/cell.py"]
    assert mentioned_paths("MubarizZaffar/VPR-Bench `datasets/SPEDTEST/ReadMe.txt`") == []
    assert mentioned_paths("`datasets/Nordland/ground_truth_new.npy` @ `77ad30f`") == []
    assert mentioned_paths("`results/<run-id>/metrics.csv`, `results/RID`") == []
    assert not resolves("vprbench.diagnostics.retrieval_auc")
    assert resolves("vprbench.plugins.diagnostics.retrieval_auc")


PAGES = [*doc_pages(), *experiment_pages()]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_named_path_exists(page):
    missing = sorted({p for p in mentioned_paths(page.read_text()) if not (ROOT / p).exists()})
    assert missing == [], f"{page.relative_to(ROOT)} names paths that do not exist: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_dotted_name_resolves(page):
    from vprbench.plugins.extensions import GROUPS  # entry-point group names, not code

    names = sorted({m.group(1).rstrip(".") for m in DOTTED.finditer(page.read_text())})
    missing = [n for n in names if not resolves(n) and n not in GROUPS]
    assert missing == [], f"{page.relative_to(ROOT)} names code that does not exist: {missing}"


def test_no_comment_cites_a_document_outside_the_repository():
    """Comments and pages cite docs/architecture.md; the design card they came from is not shipped."""
    cites = [f"{p.relative_to(ROOT)}:{i}" for room in ("vprbench", "methods", "datasets", "docs", "tests")
             for p in sorted((ROOT / room).rglob("*")) if p.suffix in (".py", ".md", ".toml")
             for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
             if "DESIGN" + ".md" in line]
    assert cites == [], f"cite docs/architecture.md instead: {cites}"


def test_no_file_keeps_a_merge_conflict():
    """A merge left ``<<<<<<<``/``>>>>>>>`` rows in docs/condition-invariance.md once (two versions of a
    measured row, both printed); no tracked text file may keep a conflict's markers."""
    import subprocess

    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    marker = re.compile(r"^(<{7} |>{7} |={7}$)", re.M)
    kept = [f for f in files if f.endswith((".py", ".md", ".toml", ".txt", ".csv", ".json", ".cfg", ".yml"))
            and (ROOT / f).is_file() and marker.search((ROOT / f).read_text(errors="replace"))]
    assert kept == [], f"resolve the merge conflict in {kept}"
