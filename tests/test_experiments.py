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


def _leakage_script():
    import importlib.util

    path = ROOT / "experiments" / "condition-invariance" / "leakage_vs_auc.py"
    spec = importlib.util.spec_from_file_location("leakage_vs_auc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_run(folder, units):
    """A run folder with only what leakage_vs_auc.py reads: ``units`` = [(method, seed, probe, auc)]."""
    import json

    folder.mkdir()
    methods, rows = {}, ["dataset,method,seed,matcher,status,pair,auc"]
    for method, seed, probe, auc in units:
        key = f"sw/{method}" + (f"@seed{seed}" if seed is not None else "")
        methods[key] = {"diagnostics": {"condition_probe": probe, "condition_probe_chance": 1 / 3}}
        for pair, a in (("a-b", auc - 0.1), ("a-c", auc + 0.1)):
            rows.append(f"sw,{method},{'' if seed is None else seed},seqslam,ok,{pair},{a}")
    (folder / "run.json").write_text(json.dumps({"methods": methods}))
    (folder / "metrics.csv").write_text("\n".join(rows) + "\n")


def test_leakage_vs_auc_counts_a_unit_given_by_two_runs_once(tmp_path):
    """Raw pixels scored by two runs of one dataset are one point, not two (the first run's)."""
    import pandas as pd

    script = _leakage_script()
    _write_run(tmp_path / "one", [("seqslam-sad", None, 0.99, 0.62), ("mdfl", 0, 1.0, 0.37)])
    _write_run(tmp_path / "two", [("seqslam-sad", None, 0.98, 0.60), ("mdfl", 1, 0.97, 0.70)])
    df = pd.concat([script.points(tmp_path / r, "seqslam") for r in ("one", "two")], ignore_index=True)
    assert len(df) == 4
    kept, dropped = script.unique(df)
    assert dropped == 1 and len(kept) == 3
    raw = kept[kept.method == "seqslam-sad"]
    assert raw.probe.tolist() == [0.99] and raw.auc.round(6).tolist() == [0.62]
    assert sorted(kept[kept.method == "mdfl"].seed.tolist()) == [0, 1]
