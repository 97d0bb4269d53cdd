"""Score one (dataset, method, reference, query) cell with both matchers.

Every value in a matcher's row comes from that matcher: SeqSLAM gives one match per query, so its
row has R@1 (its match is correct) and no R@5; the single-image row ranks references, so it has
both. A row whose metrics cannot mean anything — the matcher scored no query, or no query has a
true match — gets NaN values, status ``n/a`` and a reason, never a number such as 0.000.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .ground_truth import GroundTruth

from .matching import SeqSLAMConfig, seqslam, single_image, top_k
from .metrics import PRCurve, auc, extended_precision, pr_curve, recall_at_1, recall_at_100_precision, recall_at_k

VALUE_KEYS = ("auc", "r_at_1", "r_at_5", "r_at_100p", "extended_precision")


def evaluate_cell(D: np.ndarray, gt: GroundTruth, matcher: SeqSLAMConfig, single_confidence: str = "ratio"
                  ) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve]]:
    """Metrics and PR curves of the ``seqslam`` and ``single`` matchers on ``D[ref, query]``.

    Returns ``({matcher: metric dict}, {matcher: curve})``; each metric dict has ``status``
    (``ok`` or ``n/a``) and ``reason`` (why not, with the fix).
    """
    ranked = top_k(D, 5)
    results = {"seqslam": seqslam(D, matcher),
               "single": single_image(D, single_confidence, matcher.r_window)}
    n_pos = int(gt.has_match.sum())
    rows: dict[str, dict[str, Any]] = {}
    curves: dict[str, PRCurve] = {}
    for name, res in results.items():
        curve = pr_curve(res.best_ref, res.confidence, gt)
        curves[name] = curve
        n_scored = int((res.scored & ~np.isnan(res.confidence)).sum())
        row = {
            "auc": auc(curve),
            "r_at_1": recall_at_k(ranked[:, :1], gt) if name == "single" else recall_at_1(res.best_ref, gt),
            "r_at_5": recall_at_k(ranked, gt) if name == "single" else float("nan"),
            "r_at_100p": recall_at_100_precision(curve),
            "extended_precision": extended_precision(curve),
            "n_queries": gt.n_query,
            "n_queries_with_match": n_pos,
            "n_unscored": gt.n_query - n_scored,
            "status": "ok",
            "reason": "",
        }
        reason = ""
        if n_pos == 0:
            reason = (f"none of the {gt.n_query} queries has a true match, so recall is undefined; check the "
                      "ground truth (tolerance, radius, positions.csv, ground_truth_new.npy)")
        elif n_scored == 0:
            reason = (f"{name} scored none of the {gt.n_query} queries"
                      + (f" (SeqSLAM needs more than ds={matcher.ds} query frames); lower --set matcher.ds=… "
                         "or use more test frames" if name == "seqslam" else ""))
        if reason:
            row.update({k: float("nan") for k in VALUE_KEYS}, status="n/a", reason=reason)
        rows[name] = row
    return rows, curves
