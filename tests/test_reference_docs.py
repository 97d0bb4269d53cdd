"""The reference pages generated from the code (docs/cli.md, docs/configuration-keys.md,
docs/metrics-columns.md) are current:
each equals what ``python docs/generate_reference.py`` writes now."""
from __future__ import annotations

import importlib.util
import sys

import pytest
from doc_blocks import ROOT


def generator():
    spec = importlib.util.spec_from_file_location("generate_reference", ROOT / "docs" / "generate_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("generate_reference", module)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("page", ["cli.md", "configuration-keys.md", "metrics-columns.md"])
def test_reference_page_is_current(page):
    written = (ROOT / "docs" / page).read_text()
    assert written == generator().PAGES[page](), (
        f"docs/{page} is stale: run `python docs/generate_reference.py` and commit the result")


def test_every_option_and_key_is_on_its_page():
    """The pages hold what they claim: a --set key of every section and every run option."""
    gen = generator()
    cli, keys = gen.cli_page(), gen.configuration_page()
    for option in ("--methods", "--set KEY=VALUE", "--out OUT", "--no-resume", "--paper", "--trust-unverified"):
        assert option in cli
    from vprbench.plugins.method_registry import BUILTINS
    from vprbench.scoring.matching import SeqSLAMConfig
    import dataclasses

    for f in dataclasses.fields(SeqSLAMConfig):
        assert f"| `matcher.{f.name}` |" in keys
    assert "| `matcher.ds` | int | `10` | >= 1, <= 1000000000 |" in keys
    for name in BUILTINS:
        assert f"### `{name}`" in keys
