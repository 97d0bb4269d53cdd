"""Scoring from Python (notebooks): descriptors or a difference matrix in, PR curves and metrics out.

:func:`score` runs the benchmark's own matchers and metrics (:func:`vprbench.scoring.cell_scoring.evaluate_cell`),
so its numbers are the ones ``vprbench run`` writes to ``metrics.csv`` for the same descriptors
and settings.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from vprbench.errors import ConfigError
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig
from vprbench.scoring.metrics import PRCurve
from vprbench.scoring.soft_ground_truth import SOFT_MODES
from vprbench.plugins.method import make_config
from vprbench.store.run_format import DEFAULT_RECALL_AT, metric_columns


@dataclass
class Evaluation:
    """What :func:`score` returns.

    Attributes:
        metrics: matcher (``"seqslam"``, ``"single"``) → the values of a ``metrics.csv`` row:
            ``auc``, ``r_at_<N>``, ``r_at_100p``, ``extended_precision`` (floats, NaN where not
            defined), the query counts, ``status`` and ``reason``.
        curves: matcher → its :class:`~vprbench.scoring.metrics.PRCurve`.
    """

    metrics: dict[str, dict[str, Any]]
    curves: dict[str, PRCurve]

    def table(self):
        """The metrics as a pandas DataFrame, one row per matcher, columns as in ``metrics.csv``."""
        import pandas as pd

        keys = [c for c in metric_columns(k for row in self.metrics.values() for k in row)
                if any(c in row for row in self.metrics.values())]
        return pd.DataFrame([{k: row.get(k) for k in keys} for row in self.metrics.values()],
                            index=pd.Index(list(self.metrics), name="matcher"))


def score(ref: np.ndarray | None = None, query: np.ndarray | None = None,
          ground_truth: GroundTruth | Sequence[Sequence[int]] | None = None, *, D: np.ndarray | None = None,
          metric: str = "l2", matcher: SeqSLAMConfig | dict[str, Any] | None = None,
          single_confidence: str = "ratio", recall_at: Sequence[int] = DEFAULT_RECALL_AT,
          recall_over: str = "matchable", soft_ground_truth: str = "mask") -> Evaluation:
    """PR curves and metrics of SeqSLAM and single-image matching for one reference/query pair.

    Args:
        ref, query: ``(N_ref, D)`` and ``(N_query, D)`` descriptors (frames in route order, as
            SeqSLAM needs); or leave them out and give ``D``.
        ground_truth: a :class:`GroundTruth` (``GroundTruth.aligned(n_ref, n_query, tolerance)``,
            ``.from_positions(...)``), or one list of true reference indices per query.
        D: ``(N_ref, N_query)`` difference matrix, lower = more similar, instead of descriptors.
        metric: ``"l1"``, ``"l2"`` or ``"cosine"`` between descriptors.
        matcher: SeqSLAM parameters (:class:`SeqSLAMConfig` or a dict such as ``{"ds": 10}``).
        single_confidence: single-image confidence, ``"ratio"`` or ``"distance"``.
        recall_at: recall@N values besides 1 and 5.
        recall_over: recall@N's denominator: ``"matchable"`` (queries with a true match) or
            ``"all"`` (every query, as VPR-methods-evaluation divides).
        soft_ground_truth: how a best match on a soft-only reference (``GroundTruth.from_matrices(
            GThard, GTsoft)``) counts: ``"mask"`` (VPR_Tutorial's createPR), ``"hard"`` or ``"skip"``
            (see :mod:`vprbench.scoring.soft_ground_truth`).

    Raises:
        ConfigError: inputs missing, of the wrong shape, or not matching the ground truth.
    """
    from vprbench.scoring.cell_scoring import evaluate_cell
    from vprbench.scoring.settings import CellSettings

    if (D is None) == (ref is None or query is None):
        raise ConfigError("score: give either ref and query descriptors or a difference matrix D=…, not both or neither")
    if D is None:
        from vprbench.scoring.distances import pairwise_distances

        ref, query = np.asarray(ref, dtype=np.float32), np.asarray(query, dtype=np.float32)
        if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
            raise ConfigError(f"score: ref and query must be (N, D) with the same D, got {ref.shape} and {query.shape}")
        D = pairwise_distances(ref, query, metric)
    D = np.asarray(D, dtype=np.float32)
    if D.ndim != 2 or not np.isfinite(D).all():
        raise ConfigError(f"score: D must be a finite (N_ref, N_query) matrix, got shape {D.shape}")
    if ground_truth is None:
        raise ConfigError("score: ground_truth is missing; e.g. GroundTruth.aligned(n_ref, n_query, tolerance=1)")
    gt = ground_truth if isinstance(ground_truth, GroundTruth) else GroundTruth.explicit(list(ground_truth), D.shape[0])
    if (gt.n_ref, gt.n_query) != D.shape:
        raise ConfigError(f"score: the ground truth is for {gt.n_ref} references × {gt.n_query} queries, the "
                          f"descriptors give {D.shape[0]} × {D.shape[1]}")
    config = matcher if isinstance(matcher, SeqSLAMConfig) else make_config(SeqSLAMConfig, matcher, "matcher")
    if recall_over not in ("matchable", "all"):
        raise ConfigError(f"score: recall_over={recall_over!r}; use 'matchable' or 'all'")
    if soft_ground_truth not in SOFT_MODES:
        raise ConfigError(f"score: soft_ground_truth={soft_ground_truth!r}; use one of {', '.join(SOFT_MODES)}")
    try:
        settings = CellSettings(config, single_confidence, tuple(recall_at), recall_over, soft_ground_truth)
    except ConfigError as exc:
        raise ConfigError(f"score: {exc}") from None
    rows, curves = evaluate_cell(D, gt, settings)
    return Evaluation(rows, curves)
