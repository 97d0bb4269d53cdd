"""The qualitative example strips: which queries are shown, in which order."""
import numpy as np
import pandas as pd

from vprbench.report.examples import pick_examples


def predictions(rows):
    return pd.DataFrame(rows, columns=["matcher", "query", "best_ref", "confidence", "correct", "has_match", "soft"])


def test_false_positives_first_by_confidence_then_correct_ones():
    pred = predictions([
        ("single", 0, 3, 0.2, 0, 1, 0),       # wrong, low confidence
        ("single", 1, 1, 0.9, 1, 1, 0),       # correct, most confident
        ("single", 2, 7, 0.8, 0, 0, 0),       # no true match: a false positive
        ("single", 3, 2, 0.95, 0, 1, 1),      # soft ("don't care"): never shown as wrong
        ("single", 4, -1, np.nan, 0, 1, 0),   # unscored
        ("single", 5, 5, 0.5, 1, 1, 0),       # correct
        ("single", 6, 6, 0.6, 0, 1, 0),       # wrong
    ])
    assert pick_examples(pred, 8)["query"].tolist() == [2, 6, 0, 1, 5]
    assert pick_examples(pred, 2)["query"].tolist() == [2, 6]
