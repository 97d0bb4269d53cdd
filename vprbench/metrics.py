"""VPR metrics: PR curve, AUC, R@K, R@100P and Extended Precision.

Definitions (also in README.md):

* A query's prediction is **correct** if its best reference is one of its true matches.
* The **PR curve** sweeps the confidence threshold ``t`` from the most confident query down. At
  ``t``, the accepted queries are those scored with confidence ≥ ``t``; ``TP`` are accepted and
  correct, ``FP`` accepted and not correct (a query without any true match can only be a false
  positive). ``precision = TP / (TP + FP)``; ``recall = TP / Q⁺`` where **Q⁺ is the number of
  queries with at least one true match** — queries the matcher could not score stay in Q⁺.
  Tied confidences enter together (one point per distinct threshold).
* **Soft ground truth** (VPR_Tutorial's ``GTsoft``): a query whose best reference is one of its
  soft, "don't care" references (near the place but not a required match) is left out of the
  sweep — neither a true nor a false positive — and stays in Q⁺ if it has a true match. This is
  how ``createPR(S, GThard, GTsoft)`` of Schubert et al. (2023) keeps such matches from counting
  as false positives; without soft references every number is as before.
* **AUC**: trapezoid-rule area under the curve, starting from (recall 0, precision 1).
* **R@100P**: the largest recall among points with precision 1 (0 if there is none).
* **EP** (Extended Precision, VPR-Bench): ``(P_R0 + R_P100) / 2`` with ``P_R0`` the precision at
  the lowest recall point of the curve (the most confident threshold).
* **R@K** (single image): fraction of Q⁺ whose K nearest references contain a true match.

Written by hand because library PR curves (e.g. scikit-learn's) divide recall by the accepted
positives, not by Q⁺, and cannot express unscored queries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ground_truth import GroundTruth


@dataclass
class PRCurve:
    """Precision and recall at each distinct confidence threshold, most confident first.

    Attributes:
        thresholds: ``(T,)`` confidence thresholds, descending.
        precision: ``(T,)``.
        recall: ``(T,)``, non-decreasing.
        n_positive: Q⁺, the recall denominator.
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    n_positive: int


def pr_curve(best_ref: np.ndarray, confidence: np.ndarray, gt: GroundTruth) -> PRCurve:
    """PR curve of a matcher's output against ground truth (see the module docstring)."""
    best_ref = np.asarray(best_ref)
    confidence = np.asarray(confidence, dtype=np.float64)
    if len(best_ref) != gt.n_query or len(confidence) != gt.n_query:
        raise ValueError(f"{len(best_ref)} predictions for {gt.n_query} queries")
    correct = gt.is_correct(best_ref)
    n_pos = int(gt.has_match.sum())
    # Only NaN means "not scored": +inf is the surest a matcher can be, -inf the least sure.
    scored = (best_ref >= 0) & ~np.isnan(confidence) & ~gt.is_soft(best_ref)
    conf = confidence[scored]
    corr = correct[scored]
    order = np.argsort(-conf, kind="stable")
    conf, corr = conf[order], corr[order]
    if len(conf) == 0:
        empty = np.zeros(0)
        return PRCurve(empty, empty, empty, n_pos)
    tp = np.cumsum(corr)
    fp = np.cumsum(~corr)
    # One point per distinct threshold: the last position of each run of equal confidences.
    # (Compare neighbours directly: np.diff of two equal infinities is NaN, not 0.)
    last = np.r_[np.flatnonzero(conf[1:] != conf[:-1]), len(conf) - 1]
    tp, fp = tp[last].astype(np.float64), fp[last].astype(np.float64)
    precision = tp / (tp + fp)
    recall = tp / n_pos if n_pos else np.zeros_like(tp)
    return PRCurve(conf[last], precision, recall, n_pos)


def auc(curve: PRCurve) -> float:
    """Trapezoid-rule area under the PR curve, starting at (recall 0, precision 1)."""
    if len(curve.recall) == 0:
        return 0.0
    r = np.r_[0.0, curve.recall]
    p = np.r_[1.0, curve.precision]
    return float(np.sum(np.diff(r) * (p[1:] + p[:-1]) / 2.0))


def recall_at_100_precision(curve: PRCurve) -> float:
    """Largest recall at precision 1.0 (0 if the most confident prediction is already wrong)."""
    perfect = curve.precision >= 1.0 - 1e-12
    return float(curve.recall[perfect].max()) if perfect.any() else 0.0


def extended_precision(curve: PRCurve) -> float:
    """VPR-Bench's EP: mean of the precision at the lowest recall and R@100P."""
    if len(curve.precision) == 0:
        return 0.0
    return float((curve.precision[0] + recall_at_100_precision(curve)) / 2.0)


def recall_at_k(ranked_refs: np.ndarray, gt: GroundTruth) -> float:
    """R@K from ``(n_query, K)`` ranked reference indices: share of Q⁺ with a true match in the top K."""
    has = gt.has_match
    if not has.any():
        return 0.0
    return float(gt.hit_in_top_k(ranked_refs)[has].mean())


def recall_at_1(best_ref: np.ndarray, gt: GroundTruth) -> float:
    """Share of Q⁺ whose best reference is correct (unscored queries count as misses)."""
    has = gt.has_match
    return float(gt.is_correct(best_ref)[has].mean()) if has.any() else 0.0
