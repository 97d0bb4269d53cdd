"""Score one (dataset, method, reference, query) cell with both matchers."""
from __future__ import annotations

from typing import Any

import numpy as np

from vprbench.datasets.ground_truth import GroundTruth

from .matching import SeqSLAMConfig, seqslam, single_image, top_k
from .metrics import PRCurve, auc, extended_precision, pr_curve, recall_at_1, recall_at_100_precision, recall_at_k


def evaluate_cell(D: np.ndarray, gt: GroundTruth, matcher: SeqSLAMConfig, single_confidence: str = "ratio"
                  ) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve]]:
    """Metrics and PR curves of the ``seqslam`` and ``single`` matchers on ``D[ref, query]``.

    Returns ``({matcher: metric dict}, {matcher: curve})``.
    """
    ranked = top_k(D, 5)
    r1_single = recall_at_k(ranked[:, :1], gt)
    r5 = recall_at_k(ranked, gt)
    results = {"seqslam": seqslam(D, matcher),
               "single": single_image(D, single_confidence, matcher.r_window)}
    rows: dict[str, dict[str, Any]] = {}
    curves: dict[str, PRCurve] = {}
    for name, res in results.items():
        curve = pr_curve(res.best_ref, res.confidence, gt)
        curves[name] = curve
        rows[name] = {
            "auc": auc(curve),
            "r_at_1": r1_single if name == "single" else recall_at_1(res.best_ref, gt),
            "r_at_5": r5,
            "r_at_100p": recall_at_100_precision(curve),
            "extended_precision": extended_precision(curve),
            "n_queries": gt.n_query,
            "n_queries_with_match": int(gt.has_match.sum()),
            "n_unscored": int((~res.scored).sum()),
        }
    return rows, curves
