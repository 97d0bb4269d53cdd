"""An extension in one file: a matcher (``vprbench run --plugin examples/extending/my_matcher.py ...``).

``nn-distance``: each query's nearest reference, with the negative distance as confidence (the
convention of VPR-Bench), whatever ``single_confidence`` the run uses. Every cell gets a row for it
in ``metrics.csv``, a PR curve ``pr/…__nn-distance.csv`` and its rows in ``predictions/``.

A matcher takes ``D[ref, query]`` (``(n_ref, n_query)`` float32, lower = more similar) and the
cell's settings (``config.matcher``: the run's ``matcher.*`` values; ``config.single_confidence``)
and returns a :class:`vprbench.MatchResult`: ``best_ref`` ``(n_query,)`` int (-1: not scored) and
``confidence`` ``(n_query,)`` float (higher = surer, NaN: not scored). Under
``metrics.soft_ground_truth=mask`` it gets ``D`` with each query's soft-only references at +inf.
"""
from __future__ import annotations

import numpy as np

import vprbench


@vprbench.register_matcher("nn-distance", title="nearest neighbour, distance confidence")
def nn_distance(D: np.ndarray, config) -> vprbench.MatchResult:
    """Best reference per query (ties: the lowest index) and ``-distance`` as its confidence."""
    best = np.argmin(D, axis=0).astype(np.int64)
    return vprbench.MatchResult(best, -D[best, np.arange(D.shape[1])].astype(np.float64))
