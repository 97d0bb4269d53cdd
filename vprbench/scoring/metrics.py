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
* **R@K** (single image): fraction of Q⁺ whose K nearest references contain a true match — or,
  with ``over="all"`` (the setting ``metrics.recall_over``), of all Q queries, a query without a
  true match counting as a miss, as VPR-methods-evaluation and VPR-Bench divide. The two differ by
  the factor Q⁺/Q exactly; the PR curve and the measures taken from it (AUC, R@100P, EP) always
  divide by Q⁺.

Written by hand because library PR curves (e.g. scikit-learn's) divide recall by the accepted
positives, not by Q⁺, and cannot express unscored queries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.registry import Cell, register_metric


@dataclass
class QueryOutcome:
    """What one matcher did with each query of a cell — all a PR curve is computed from.

    Attributes:
        best_ref: ``(Q,)`` int, the best reference (−1: not scored).
        confidence: ``(Q,)`` float64, NaN where not scored.
        correct: ``(Q,)`` bool, ``best_ref`` is a true match.
        has_match: ``(Q,)`` bool, the query has at least one true match (counts in Q⁺).
    """

    best_ref: np.ndarray
    confidence: np.ndarray
    correct: np.ndarray
    has_match: np.ndarray

    @classmethod
    def of(cls, best_ref: np.ndarray, confidence: np.ndarray, gt: GroundTruth) -> "QueryOutcome":
        """The outcome of a matcher's output against ``gt`` (a query matched to a soft reference
        is left out of the sweep, as in :func:`pr_curve`)."""
        best_ref = np.asarray(best_ref, dtype=np.int64)
        soft = gt.is_soft(best_ref)
        scored = (best_ref >= 0) & ~soft
        return cls(np.where(scored, best_ref, -1), np.where(scored, np.asarray(confidence, dtype=np.float64), np.nan),
                   gt.is_correct(best_ref) & scored, np.asarray(gt.has_match, dtype=bool))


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


#: Denominators of recall@N (``metrics.recall_over``): the queries with a true match (Q⁺), or all.
RECALL_OVER = ("matchable", "all")


def _recall_of(hits: np.ndarray, gt: GroundTruth, over: str) -> float:
    """Share of hits over the denominator ``over`` (see :data:`RECALL_OVER`)."""
    if over not in RECALL_OVER:
        raise ValueError(f"recall over {over!r}: use one of {', '.join(RECALL_OVER)}")
    has = gt.has_match
    if not has.any():  # no query can be right: recall is undefined (the caller reports n/a)
        return 0.0
    return float(hits[has].mean()) if over == "matchable" else float(hits.sum() / len(hits))


def recall_at_k(ranked_refs: np.ndarray, gt: GroundTruth, over: str = "matchable") -> float:
    """R@K from ``(n_query, K)`` ranked reference indices: share of Q⁺ (``over="matchable"``) or of
    all queries (``over="all"``) with a true match in the top K."""
    return _recall_of(gt.hit_in_top_k(ranked_refs), gt, over)


def recall_at_1(best_ref: np.ndarray, gt: GroundTruth, over: str = "matchable") -> float:
    """Share of Q⁺ (or of all queries) whose best reference is correct (unscored queries count as misses)."""
    return _recall_of(gt.is_correct(best_ref), gt, over)


# The built-in metric columns of metrics.csv, in column order (vprbench.scoring.registry): each a
# function of one matcher's Cell.

@register_metric("auc", label="AUC")
def auc_metric(cell: Cell) -> float:
    """Area under the matcher's PR curve (trapezoid rule, from recall 0 at precision 1)."""
    return auc(cell.curve)


@register_metric("r_at_1", label="R@1")
def r_at_1_metric(cell: Cell) -> float:
    """Share of the queries (``metrics.recall_over``) whose best match is a true one (single: its top-1)."""
    if cell.matcher == "single":
        return recall_at_k(cell.ranked[:, :1], cell.gt, cell.settings.recall_over)
    return recall_at_1(cell.result.best_ref, cell.gt, cell.settings.recall_over)


@register_metric("r_at_5", label="R@5", matchers=("single",))  # one match per query: no R@5 for the others
def r_at_5_metric(cell: Cell) -> float:
    """Share of the queries (``metrics.recall_over``) with a true match among their 5 nearest references."""
    return recall_at_k(cell.ranked[:, :5], cell.gt, cell.settings.recall_over)


@register_metric("r_at_100p", label="R@100P")
def r_at_100p_metric(cell: Cell) -> float:
    """The largest recall of the matcher's PR curve at precision 1 (0 if none)."""
    return recall_at_100_precision(cell.curve)


@register_metric("extended_precision", label="EP")
def extended_precision_metric(cell: Cell) -> float:
    """VPR-Bench's Extended Precision: the mean of the precision at the lowest recall and R@100P."""
    return extended_precision(cell.curve)


#: Resamples per block of :func:`bootstrap_auc`: a block's ``(rows, Q)`` temporaries stay in the CPU's
#: cache instead of faulting in fresh pages per call (2.5× faster at 1,000 × 350 than one block).
BOOTSTRAP_BLOCK = 128


def bootstrap_auc(outcome: QueryOutcome, weights: np.ndarray) -> np.ndarray:
    """:func:`auc` of ``outcome`` under each row of query ``weights`` — a bootstrap in one pass.

    A bootstrap resample is a count per query (how often it was drawn), so rather than building
    each resample the curve is recomputed with those counts as weights: the order of confidences
    and the runs of tied confidences are the same in every resample, and only the running TP/FP
    sums change. With all weights 1 the result equals ``auc(pr_curve(...))`` exactly.

    Args:
        outcome: the cell's per-query outcome (``Q`` queries).
        weights: ``(B, Q)`` non-negative counts, e.g. ``rng.multinomial(Q, [1/Q]*Q, size=B)``.

    Returns:
        ``(B,)`` float64 AUCs; NaN for a resample with no query that has a true match.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != len(outcome.best_ref):
        raise ValueError(f"weights must be (B, {len(outcome.best_ref)}), got {w.shape}")
    n_pos = w @ outcome.has_match.astype(np.float64)
    conf = outcome.confidence
    scored = np.flatnonzero((outcome.best_ref >= 0) & ~np.isnan(conf))
    out = np.full(len(w), np.nan)
    if len(scored) == 0:
        out[n_pos > 0] = 0.0
        return out
    order = scored[np.argsort(-conf[scored], kind="stable")]
    c = conf[order]
    last = np.r_[np.flatnonzero(c[1:] != c[:-1]), len(c) - 1]  # one point per distinct threshold
    right = outcome.correct[order]
    # TP at a threshold: the running sum over the correct queries alone, read after as many of them
    # as the threshold accepts (FP likewise) — the same additions as a running sum over every query
    # with the others' weights zeroed, as x + 0.0 == x, so the same bytes, in half the passes.
    tp_at, fp_at = np.cumsum(right)[last], np.cumsum(~right)[last]
    right_cols, wrong_cols = order[right], order[~right]
    # Blocks of even size, so none holds a single row where B > 1: a one-row block's running sums are
    # laid out differently (C- rather than F-contiguous) and summed in another order, another last bit.
    blocks = max(1, -(-len(w) // BOOTSTRAP_BLOCK))
    bounds = [len(w) * i // blocks for i in range(blocks + 1)]
    for lo, hi in zip(bounds, bounds[1:]):
        rows = slice(lo, hi)
        area = _weighted_auc(w[rows], right_cols, wrong_cols, tp_at, fp_at, n_pos[rows])
        out[rows] = np.where(n_pos[rows] > 0, area, out[rows])
    return out


def _running_sums(w: np.ndarray, cols: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``(b, T)``: the running sum of ``w[:, cols]`` after ``at[t]`` of its columns (0 after none)."""
    sums = np.zeros((len(w), len(cols) + 1))
    np.cumsum(w[:, cols], axis=1, out=sums[:, 1:])
    return sums[:, at]


def _weighted_auc(w: np.ndarray, right: np.ndarray, wrong: np.ndarray, tp_at: np.ndarray, fp_at: np.ndarray,
                  n_pos: np.ndarray) -> np.ndarray:
    """``(b,)`` trapezoid areas of one block of resamples ``w`` (``(b, Q)``): ``right``/``wrong`` the
    correct / other scored queries in confidence order, ``tp_at``/``fp_at`` how many of each the
    ``T`` thresholds accept, ``n_pos`` ``(b,)`` the resampled Q⁺."""
    tp, fp = _running_sums(w, right, tp_at), _running_sums(w, wrong, fp_at)
    # The trapezoids of the curve r = [0, recall], p = [1, precision], computed in place in two
    # (b, T + 1) buffers: the same operations on the same values as building each array anew
    # (tests/test_bootstrap.py checks the bytes), with a third of the memory traffic.
    b, t = tp.shape
    r, p = np.empty((b, t + 1)), np.empty((b, t + 1))
    r[:, 0], p[:, 0] = 0.0, 1.0
    accepted = np.add(tp, fp, out=fp)
    none = accepted <= 0  # a threshold that accepts no drawn query sits at the start point (recall 0, precision 1)
    accepted[none] = 1.0
    np.divide(tp, accepted, out=p[:, 1:])
    p[:, 1:][none] = 1.0
    np.divide(tp, np.where(n_pos > 0, n_pos, 1)[:, None], out=r[:, 1:])
    widths = np.subtract(r[:, 1:], r[:, :-1], out=tp)
    widths *= np.add(p[:, 1:], p[:, :-1], out=fp)
    widths /= 2.0
    return np.sum(widths, axis=1)


def bootstrap_recall_at_1(outcome: QueryOutcome, weights: np.ndarray, over: str = "matchable") -> np.ndarray:
    """:func:`recall_at_1` of ``outcome`` under each row of query ``weights`` (the resampling counts
    of :func:`bootstrap_auc`): the weighted share of hits over the denominator ``over``.

    Args:
        outcome: the cell's per-query outcome (``Q`` queries); a hit is ``correct`` (a query matched
            to a soft-only reference, or not scored, is a miss, as :func:`recall_at_1` counts it).
        weights: ``(B, Q)`` non-negative counts.
        over: ``matchable`` (the queries with a true match) or ``all`` (:data:`RECALL_OVER`).

    Returns:
        ``(B,)`` float64 recalls in [0, 1]; NaN for a resample with no query that has a true match.
    """
    if over not in RECALL_OVER:
        raise ValueError(f"recall over {over!r}: use one of {', '.join(RECALL_OVER)}")
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != len(outcome.best_ref):
        raise ValueError(f"weights must be (B, {len(outcome.best_ref)}), got {w.shape}")
    has = outcome.has_match.astype(np.float64)
    n_pos = w @ has
    hits = w @ (outcome.correct & outcome.has_match).astype(np.float64)
    denominator = n_pos if over == "matchable" else w.sum(axis=1)
    out = np.full(len(w), np.nan)
    ok = n_pos > 0
    out[ok] = hits[ok] / denominator[ok]
    return out
