"""experiments/: each measurement beside its script, and every recorded choice points at one.

The code keeps only the values chosen by measuring; ``run.json`` (``methods.<key>.choices``) and
the checkpoints (``diagnostics.validation``) record each with the experiment's README section.
"""
from __future__ import annotations

import py_compile
import re
import shlex

import pytest
from doc_blocks import ROOT, blocks
from experiment_pages import assert_recorded, experiment_pages, section, slug

FOLDERS = sorted(p.parent for p in (ROOT / "experiments").glob("*/README.md"))


def test_every_experiment_is_indexed():
    index = (ROOT / "experiments" / "README.md").read_text()
    assert len(FOLDERS) >= 5
    missing = [f.name for f in FOLDERS if f"({f.name}/README.md)" not in index]
    assert missing == [], f"list these in experiments/README.md: {missing}"


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_each_readme_gives_what_command_machine_date_results(folder):
    text = (folder / "README.md").read_text()
    for part in ("**What it measures.**", "**Command", "**Machine.**", "**Date"):
        assert part in text, f"{folder.name}/README.md lacks {part}"
    assert re.search(r"\*\*Dates?:?\*\*[\s\S]{0,200}?20\d\d-\d\d-\d\d", text), f"{folder.name}: no measurement date"
    assert "2-core" in text, f"{folder.name}: name the machine"
    commands = "".join(b for lang, b in blocks(folder / "README.md") if lang == "bash")
    assert commands, f"{folder.name}/README.md has no ```bash command block"
    for script in folder.glob("*.py"):
        assert script.relative_to(ROOT).as_posix() in commands, f"{folder.name}: no command runs {script.name}"


@pytest.mark.parametrize("script", sorted((ROOT / "experiments").glob("*/*.py")), ids=lambda p: p.name)
def test_scripts_compile(script, tmp_path):
    py_compile.compile(str(script), cfile=str(tmp_path / "x.pyc"), doraise=True)


def test_experiment_command_lines_parse():
    """The ``vprbench`` lines of the experiments' commands are accepted by the CLI's parser."""
    from vprbench.cli import build_parser

    lines = [line.split("#")[0].strip() for page in experiment_pages() for lang, b in blocks(page) if lang == "bash"
             for line in b.replace("\\\n", " ").splitlines() if line.strip().startswith("vprbench ")]
    assert lines
    for line in lines:
        build_parser().parse_args(shlex.split(line)[1:])


def test_the_section_check_can_fail():
    assert slug("mdfl quick") == "mdfl-quick" and slug("Picked") == "picked"
    with pytest.raises(AssertionError, match="no heading with anchor #nope"):
        section("experiments/mdfl-weights/README.md#nope")
    with pytest.raises(AssertionError, match="does not exist"):
        section("experiments/gone/README.md#picked")
    with pytest.raises(AssertionError, match=r"does not name \['w_adv = 3'\]"):
        assert_recorded({"picked": {"w_adv": 3.0}, "chosen_by": "experiments/mdfl-weights/README.md#picked"})


@pytest.mark.parametrize("profile", ["quick", "standard", "paper"])
def test_mdfl_and_bigan_record_where_their_defaults_came_from(profile):
    from vprbench.methods.bigan import BiGAN
    from vprbench.methods.mdfl import MDFL
    from vprbench.methods.mdfl.config import PICKED_WEIGHTS, PROFILES

    mdfl = MDFL({"profile": profile}).choices
    assert mdfl["profile"]["schedule"] == PROFILES[profile] and mdfl["weights"]["picked"] == PICKED_WEIGHTS
    assert mdfl["lr"]["picked"] == MDFL().config.lr
    assert assert_recorded(mdfl) == 3
    bigan = BiGAN({"profile": profile})
    assert bigan.choices["prior"]["picked"] == bigan.cfg["prior"]
    assert assert_recorded(bigan.choices) == 2


def test_the_picked_weights_are_the_measured_tables_variants():
    from vprbench.methods.mdfl.config import PICKED_WEIGHTS

    variants = "mdfl[w_adv={w_adv:g}],mdfl[w_place={w_place:g}]".format(**PICKED_WEIGHTS)
    assert variants in (ROOT / "docs" / "measured.md").read_text()


@pytest.mark.parametrize("profile", ["quick", "standard", "paper"])
def test_cnn_gem_records_where_its_defaults_came_from(profile):
    from vprbench.methods.place_cnn.config import CHOICES, PlaceCNNConfig, profile_choice

    cfg = PlaceCNNConfig()
    assert CHOICES["picked"] == {"head": cfg.head, "lr": cfg.lr, "mining": cfg.mining,
                                 "miner_epsilon": cfg.miner_epsilon}
    assert assert_recorded(CHOICES) == 1
    assert assert_recorded(profile_choice(profile)) == 1
    assert profile_choice(profile)["schedule"]["epochs"] == PlaceCNNConfig(profile=profile).epochs
