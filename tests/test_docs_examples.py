"""Every Python example of README.md and docs/ runs, as a reader would paste it (a fresh process).

The TOML examples and the command lines of the same pages are checked in test_traps_core.py
(each configures a valid run, or its options parse), the ``vprbench.score`` example in
test_exchange.py (its output too).
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
from doc_blocks import ROOT, doc_pages, python_blocks
from experiment_pages import experiment_pages


def test_every_page_is_linked_from_the_readme():
    readme = (ROOT / "README.md").read_text()
    missing = [p.name for p in doc_pages()[1:] if f"docs/{p.name}" not in readme]
    assert missing == [], f"link these from README.md: {missing}"


def test_readme_is_a_front_door():
    """The README stays short: what it is, the two commands, what they print, a real dataset, the
    methods, datasets and matchers, links; the reference lives in docs/, measurements in experiments/."""
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


def test_every_relative_link_resolves():
    import re

    broken = []
    for page in [*doc_pages(), *experiment_pages()]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} → {target}")
    assert broken == []


@pytest.mark.slow
@pytest.mark.parametrize("page,code", python_blocks(), ids=lambda v: v if v.endswith(".md") else "")
def test_python_example_runs(page, code, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "VPRBENCH_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, f"{page}: the example failed:\n{done.stderr[-3000:]}"
