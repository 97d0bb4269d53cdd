"""Soft ground truth (VPR_Tutorial's ``GTsoft``): three ways to score it, one setting.

``GTsoft`` marks references near a query's place but not close enough to be required; its entries
outside ``GThard`` are the query's *soft-only* references (:attr:`GroundTruth.soft`). What a best
match there means is the setting ``metrics.soft_ground_truth``:

``mask`` (default)
    The tutorial's own rule. ``createPR(S, GThard, GTsoft)`` of stschubert/VPR_Tutorial (the
    version that accepted ``GTsoft``, ``evaluation/metrics.py`` at ``4a57070``) sets every
    soft-only similarity to ``min(S)`` *before* it takes each query's best match, and its
    ``recallAtK`` did the same before ranking. Here: a query's soft-only references are not
    candidates for its best match (their distances are ``+inf`` for that query — so the
    single-image best, its ratio's second best and the top-K ranking skip them), and SeqSLAM's
    start scores that would match one are ``+inf`` for that query. Every other query's output
    is unchanged; an evaluation may do this because it only removes "don't care" candidates. A
    query all of whose references are soft-only is not scored.
``hard``
    ``GTsoft`` is the hard ground truth: a best match anywhere in it is correct. The tutorial's
    advice since January 2025 (its ``createPR`` refuses ``GTsoft`` with single-best matching:
    "use dilated hard ground truth directly").
``skip``
    vprbench up to 0.1 (``aad9581``): the matcher's best match is kept, and a query whose best
    match is soft-only leaves the PR sweep (neither true nor false positive) but stays in Q⁺.
    Much harsher than the tutorial where many best matches are soft-only, and kept only so old
    numbers can be reproduced.

Without soft references the three are the same computation, so every other dataset's numbers do
not depend on the setting.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import MatchResult, SeqSLAMConfig, contrast_enhance, local_contrast, sequence_search
from vprbench.scoring.seqslam_window import window_lead

#: ``metrics.soft_ground_truth`` values (see the module docstring), the default first.
SOFT_MODES = ("mask", "hard", "skip")


def has_soft(gt: GroundTruth) -> bool:
    """True if some query has a soft-only reference."""
    return gt.soft is not None and any(len(s) for s in gt.soft)


def scored_ground_truth(gt: GroundTruth, mode: str) -> GroundTruth:
    """The ground truth the metrics use under ``mode``: ``hard`` makes every soft reference a true
    match (and leaves no soft-only ones); ``mask`` and ``skip`` keep ``gt`` as it is."""
    if mode not in SOFT_MODES:
        raise ValueError(f"soft_ground_truth {mode!r}: use one of {', '.join(SOFT_MODES)}")
    if mode != "hard" or gt.soft is None:
        return gt
    joined = [np.union1d(m, s).astype(np.int64) for m, s in zip(gt.matches, gt.soft)]
    return GroundTruth(joined, gt.n_ref, gt.kind, None)


def masked_distances(D: np.ndarray, gt: GroundTruth) -> np.ndarray:
    """``D`` with each query's soft-only references at ``+inf`` (a float32 copy)."""
    out = np.array(D, dtype=np.float32, copy=True)
    for q, refs in enumerate(gt.soft or []):
        if len(refs):
            out[refs, q] = np.inf
    return out


def unscore_masked(result: MatchResult, gt: GroundTruth) -> MatchResult:
    """Queries whose every candidate was masked (their best is still soft-only, or its distance is
    infinite) become unscored: ``-1`` and NaN."""
    best = np.asarray(result.best_ref, dtype=np.int64).copy()
    conf = np.asarray(result.confidence, dtype=np.float64).copy()
    lost = gt.is_soft(best) | ~np.isfinite(conf) & (best >= 0)
    best[lost], conf[lost] = -1, np.nan
    return MatchResult(best, conf)


def _excluded_starts(refs: np.ndarray, n_ref: int, lead: int) -> np.ndarray:
    """SeqSLAM start rows whose match (``min(start + lead, n_ref - 1)``; ``lead``: ``ds/2``
    centred, ``ds`` trailing) is one of ``refs``."""
    starts = [np.asarray(refs, dtype=np.int64) - lead]
    if n_ref - 1 in refs:  # every start past the end is clipped to the last reference
        starts.append(np.arange(max(n_ref - 1 - lead, 0), n_ref))
    s = np.concatenate(starts)
    return np.unique(s[(s >= 0) & (s < n_ref)])


def remask_seqslam(result: MatchResult, gt: GroundTruth, config: SeqSLAMConfig,
                   enhanced_columns: Callable[[int, int], np.ndarray], n_ref: int,
                   window: str = "centred") -> MatchResult:
    """SeqSLAM's result with, for each query whose best match is soft-only, the search done again
    without the starts that match its soft-only references.

    A query's trajectories start at row ``s`` of the first column of its window and no other
    trajectory reads that cell, so ``+inf`` there removes exactly start ``s`` for that query:
    :func:`~vprbench.scoring.matching.sequence_search` on the window's ``ds + 1`` columns of the
    enhanced matrix gives the unmasked result bit for bit and the masked one for that query only.

    Args:
        enhanced_columns: ``(a, b)`` → the enhanced, shifted matrix's columns ``a:b`` with its
            ``+inf`` padding rows (as :func:`~vprbench.scoring.matching.contrast_enhance` returns).
        n_ref: the number of references.
        window: ``seqslam.window`` of ``result`` (a trailing sequence ends at its query, and its
            start + ``ds`` is the match: :mod:`~vprbench.scoring.seqslam_window`).
    """
    half = config.even_ds // 2
    lead = window_lead(window, config.even_ds)
    best = np.asarray(result.best_ref, dtype=np.int64).copy()
    conf = np.asarray(result.confidence, dtype=np.float64).copy()
    for q in np.flatnonzero(gt.is_soft(best)):
        cols = np.array(enhanced_columns(q - lead, q - lead + config.even_ds + 1), dtype=np.float32, copy=True)
        cols[_excluded_starts(gt.soft[q], n_ref, lead), 0] = np.inf
        again = sequence_search(cols, n_ref, config)  # centred on the sequence's middle column
        b, c = min(int(again.best_ref[half]) + lead - half, n_ref - 1), float(again.confidence[half])
        soft_again = len(gt.soft[q]) and np.isin(b, gt.soft[q])
        masked_all = not np.isfinite(cols[: n_ref + 1, 0]).any()
        best[q], conf[q] = (-1, np.nan) if soft_again or masked_all else (b, c)
    return MatchResult(best, conf)


def dense_enhanced(D: np.ndarray, config: SeqSLAMConfig) -> Callable[[int, int], np.ndarray]:
    """:func:`remask_seqslam`'s columns from a held ``D``: the enhancement of the whole matrix, as
    :func:`~vprbench.scoring.matching.seqslam` computes it (computed once, on first use)."""
    held: list[np.ndarray] = []
    pad = int(config.moves().max()) + 1

    def columns(a: int, b: int) -> np.ndarray:
        if not held:
            if config.enhance:
                held.append(contrast_enhance(D, config.contrast_window, pad_rows=pad))
            else:
                DD = np.full((D.shape[0] + pad, D.shape[1]), np.inf, np.float32)
                DD[: D.shape[0]] = D
                held.append(DD)
        return held[0][:, a:b]
    return columns


def streamed_enhanced(distance_columns: Callable[[int, int], np.ndarray], n_ref: int, n_query: int,
                      config: SeqSLAMConfig, block: int = 1024) -> Callable[[int, int], np.ndarray]:
    """:func:`remask_seqslam`'s columns without ``D``: ``distance_columns(a, b)`` gives ``D[:, a:b]``
    for block-aligned ranges (``a`` a multiple of ``block``, as the distances are computed in the
    dense path, so the values are its bytes). The global minimum of the enhanced matrix (the
    shift of :func:`~vprbench.scoring.matching.contrast_enhance`) takes one pass over every block,
    on first use; then only the blocks a query's window touches are computed again."""
    pad = int(config.moves().max()) + 1
    state: dict[str, float] = {}
    cache: dict[int, np.ndarray] = {}

    def enhanced_block(start: int) -> np.ndarray:
        if start not in cache:
            d = distance_columns(start, min(start + block, n_query))
            cache.clear()  # one block held at a time (windows are visited in query order)
            cache[start] = local_contrast(d, config.contrast_window) if config.enhance else np.asarray(d, np.float32)
        return cache[start]

    def columns(a: int, b: int) -> np.ndarray:
        if config.enhance and "min" not in state:
            state["min"] = min(float(enhanced_block(s).min()) for s in range(0, n_query, block))
        shift = state.get("min", 0.0)
        out = np.full((n_ref + pad, b - a), np.inf, np.float32)
        for start in range(a - a % block, b, block):
            lo, hi = max(a, start), min(b, start + block)
            out[:n_ref, lo - a : hi - a] = enhanced_block(start)[:, lo - start : hi - start]
        if config.enhance:
            out[:n_ref] -= np.float32(shift)
        return out
    return columns
