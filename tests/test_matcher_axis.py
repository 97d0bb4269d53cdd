"""Matchers as an axis (issue 26 item 1): ``--matchers`` chooses the rows of every cell, the default
run keeps exactly ``seqslam`` and ``single``, and ``delta``/``smooth`` rows equal the authors'
definition (tests/delta_authors.py) matched by cosine nearest neighbour on the same descriptors."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from delta_authors import authors_delta, authors_smooth
from scipy.spatial.distance import cdist

from vprbench.cli import main


def route(root: Path, n=60, seed=0) -> Path:
    """Two conditions of one textured route: a place every frame, slowly varying (a sequence)."""
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 255, (16, n * 4 + 32), dtype=np.uint8), (n * 8 + 64, 32))
    for k, cond in enumerate(("day", "dusk")):
        (root / cond).mkdir(parents=True)
        for i in range(n):
            img = base[:, i * 8:i * 8 + 64].astype(np.float32) * (1.0 - 0.35 * k)
            img += rng.normal(0, 12, img.shape)
            cv2.imwrite(str(root / cond / f"{i:04d}.png"), np.clip(img, 0, 255).astype(np.uint8))
    return root


def run(tmp_path, *extra) -> Path:
    data = route(tmp_path / "route")
    out = tmp_path / "out"
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(out), "--run-id", "r",
                 "--set", "dataset.tolerance=1", "--set", "matcher.ds=4", *extra]) == 0
    return out / "r"


def test_default_matchers_are_seqslam_and_single(tmp_path):
    folder = run(tmp_path)
    rows = pd.read_csv(folder / "metrics.csv")
    assert rows["matcher"].tolist() == ["seqslam", "single"]
    record = json.loads((folder / "run.json").read_text())
    assert [m["name"] for m in record["scoring"]["matchers"]] == ["seqslam", "single"]
    assert "matchers" not in record["config"] and "matcher_config" not in record["config"]


@pytest.mark.parametrize("window", [16, 8])
def test_delta_and_smooth_rows_are_the_authors_definition(tmp_path, window):
    folder = run(tmp_path, "--matchers", "seqslam,single,delta,smooth", "--set", f"delta.window={window}",
                 "--set", f"smooth.window={window}")
    rows = pd.read_csv(folder / "metrics.csv").set_index("matcher")
    assert rows.index.tolist() == ["seqslam", "single", "delta", "smooth"]
    record = json.loads((folder / "run.json").read_text())
    assert record["config"]["matcher_config"] == {"delta": {"window": window}, "smooth": {"window": window}}
    assert [m["name"] for m in record["scoring"]["matchers"]] == ["seqslam", "single", "delta", "smooth"]
    # The same descriptors, the authors' operations, their matching (cosine cdist, argmin)
    import vprbench

    ds = vprbench.get_dataset(str(tmp_path / "route"), tolerance=1)
    method = vprbench.create_method("seqslam-sad")
    ref, query = (method.describe(ds.frames(c, "test", method.input_size, method.color)) for c in ("day", "dusk"))
    gt = ds.ground_truth("day", "dusk")
    for name, op in (("delta", authors_delta), ("smooth", authors_smooth)):
        D = cdist(op(ref, window), op(query, window), "cosine")
        best = D.argmin(axis=0)
        r_at_1 = float(np.mean([int(b) in set(gt.matches[q]) for q, b in enumerate(best) if len(gt.matches[q])]))
        assert rows.loc[name, "r_at_1"] == pytest.approx(r_at_1, abs=1e-9), name
        pred = pd.read_csv(folder / "predictions" / "route" / "seqslam-sad" / "day__dusk.csv")
        assert pred[pred.matcher == name]["best_ref"].tolist() == best.tolist()
    assert np.isnan(rows.loc["delta", "r_at_5"])  # one match per query: R@N for N > 1 is single-image's


def test_an_unknown_matcher_and_parameters_of_an_unused_one_are_one_line(tmp_path, capsys):
    data = route(tmp_path / "route")
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(tmp_path / "o"),
                 "--matchers", "seqslam,deltaa"]) == 2
    assert "unknown matcher 'deltaa'; known matchers: seqslam, single, delta, smooth" in capsys.readouterr().err
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(tmp_path / "o"),
                 "--set", "delta.window=8"]) == 2
    assert "matcher.delta: 'delta' is not a matcher of this run" in capsys.readouterr().err
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(tmp_path / "o"),
                 "--matchers", "delta", "--set", "delta.window=1"]) == 2
    assert "delta.window=1 must be >= 2" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_sequence_matcher_on_unordered_frames_is_refused(tmp_path, capsys):
    data = route(tmp_path / "route")
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(tmp_path / "o"),
                 "--matchers", "single,delta", "--set", "dataset.ordered=false"]) == 2
    err = capsys.readouterr().err
    assert "matcher 'delta' follows the frames' route order, but dataset 'route'" in err


def test_list_shows_the_matchers(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "matchers (--matchers; * = used by default):" in out
    assert "  seqslam          * sequence matching (SeqSLAM)" in out and "  delta              Delta" in out
