"""The report reads each cell's checked per-query file once: later reads of the unchanged file are
copies of the first; a changed file is read and checked again."""
from __future__ import annotations

import os

import pandas as pd
import pytest

import vprbench.store.consistency as consistency
from vprbench.errors import RunFolderError

ROWS = "matcher,query,best_ref,confidence,correct,has_match,soft\nseqslam,0,3,0.5,1,1,0\nsingle,0,2,0.25,0,1,0\n"


def test_an_unchanged_file_is_parsed_once_and_a_changed_one_again(tmp_path, monkeypatch):
    path = tmp_path / "cell.csv"
    path.write_text(ROWS)
    parsed = []
    read_csv = pd.read_csv
    monkeypatch.setattr(consistency.pd, "read_csv", lambda *a, **k: parsed.append(a[0]) or read_csv(*a, **k))
    first = consistency.read_predictions(path)
    first.loc[0, "best_ref"] = 99  # a caller's edit does not reach the next caller
    again = consistency.read_predictions(path)
    assert len(parsed) == 1 and again["best_ref"].tolist() == [3, 2]
    assert consistency.outcome_of(path, "single").best_ref.tolist() == [2] and len(parsed) == 1
    path.write_text(ROWS.replace("seqslam,0,3", "seqslam,0,x"))  # same size, damaged
    os.utime(path, ns=(1, 1))
    with pytest.raises(RunFolderError, match=r"cell.csv: row 2, column best_ref holds 'x'"):
        consistency.read_predictions(path)
    assert len(parsed) == 2
