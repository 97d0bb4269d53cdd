"""An extension in one file: a metric (``vprbench run --plugin examples/extending/my_metric.py ...``).

``coverage``: the share of a cell's queries that the matcher scored (gave a best reference and a
confidence). SeqSLAM cannot score the first and last ``ds/2`` queries of a sequence, so its
coverage is below 1; single-image matching scores every query. The value is a new
``metrics.csv`` column (label ``Coverage`` in the report) in every matcher's row.

A metric is a function of one matcher's :class:`vprbench.Cell` (``cell.matcher``, ``cell.result``
with ``best_ref``/``confidence``, ``cell.gt``, ``cell.curve``, ``cell.ranked``, ``cell.settings``)
returning a float; NaN where it is undefined.
"""
from __future__ import annotations

import numpy as np

import vprbench


@vprbench.register_metric("coverage", label="Coverage")
def coverage(cell: vprbench.Cell) -> float:
    """Share of the cell's queries with a best reference and a finite confidence."""
    scored = (cell.result.best_ref >= 0) & ~np.isnan(cell.result.confidence)
    return float(scored.mean()) if len(scored) else float("nan")
