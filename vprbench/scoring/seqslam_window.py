"""SeqSLAM's sequence window, ``seqslam.window``: OpenSeqSLAM's code or the paper's description.

OpenSeqSLAM (Sünderhauf et al. 2013; ``matlab/doFindMatches.m`` of OpenSLAM-org/openslam_openseqslam
@ ``1ff633b``) scores query ``N`` with the sequence ``N - ds/2 … N + ds/2`` and reports the best
trajectory's start + ``ds/2``: a *centred* window, what :func:`~vprbench.scoring.matching.seqslam`
computes and the default. The paper (Milford & Wyeth, ICRA 2012) describes the sequence as the
``ds`` frames up to the current one, ``T - ds … T`` (openslam_openseqslam issue #1): a *trailing*
window, which uses no future frame. Both report the reference at the query's place in the
sequence on a constant-offset line (OpenSeqSLAM's convention, whatever the best speed), clipped to
the last reference. The trailing result is the centred one shifted by ``ds/2`` queries and
references (:func:`trailing_window`), so the dense and the tiled path share it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from vprbench.scoring.matching import MatchResult

#: ``seqslam.window`` values: OpenSeqSLAM's code (the default) and the paper's description.
WINDOWS = ("centred", "trailing")


@dataclass
class SeqSLAMWindowConfig:
    """The ``seqslam`` matcher's own parameters (``--set seqslam.window=trailing``).

    Attributes:
        window: which queries a query's sequence covers. ``centred`` (default, OpenSeqSLAM's
            ``doFindMatches.m``): ``T - ds/2 … T + ds/2``, the match is the trajectory's start +
            ``ds/2``, the first and last ``ds/2`` queries unscored. ``trailing`` (the ICRA 2012
            paper's description, openslam_openseqslam issue #1): ``T - ds … T``, the match is the
            start + ``ds``, the first ``ds`` queries unscored (:func:`trailing_window`).
    """

    window: Literal["centred", "trailing"] = "centred"


def window_lead(window: str, ds: int) -> int:
    """Where a query sits in its sequence of ``ds + 1`` queries (0-based): ``ds/2`` centred, ``ds``
    trailing; also the offset from a trajectory's start to the reference it reports."""
    if window not in WINDOWS:
        raise ValueError(f"unknown SeqSLAM window {window!r}; use one of {', '.join(WINDOWS)}")
    ds = int(ds) + int(ds) % 2
    return ds if window == "trailing" else ds // 2


def trailing_window(result: "MatchResult", ds: int, n_ref: int) -> "MatchResult":
    """The trailing-window result from the centred one of the same matrix and parameters.

    The trailing sequence of query ``T`` (queries ``T - ds … T``) is the centred sequence of query
    ``T - ds/2``, and its match is that trajectory's start + ``ds`` = the centred match + ``ds/2``.
    The centred match is clipped to ``n_ref - 1``; clipping once more gives
    ``min(start + ds, n_ref - 1)`` either way (a start the first clip touched is clipped again).
    Queries ``0 … ds - 1`` have no ``ds`` predecessors: unscored (``-1``, NaN), as the centred
    window's first ``ds/2``; the last ``ds/2`` queries, which the centred window cannot score, are.

    Args:
        result: :func:`seqslam` (or the tiled path's) result, ``(Q,)`` arrays, centred window.
        ds: the sequence length (made even, as :attr:`SeqSLAMConfig.even_ds`).
        n_ref: number of references.
    """
    from vprbench.scoring.matching import MatchResult

    half = (int(ds) + int(ds) % 2) // 2
    best = np.full_like(np.asarray(result.best_ref, dtype=np.int64), -1)
    conf = np.full(len(best), np.nan)
    src = np.asarray(result.best_ref, dtype=np.int64)[: max(len(best) - half, 0)]
    ok = src >= 0
    best[half:][ok] = np.minimum(src[ok] + half, n_ref - 1)
    conf[half:][ok] = np.asarray(result.confidence, dtype=np.float64)[: len(src)][ok]
    return MatchResult(best, conf)


def in_window(result: "MatchResult", window: str, ds: int, n_ref: int) -> "MatchResult":
    """``result`` (centred) for ``seqslam.window = window``: itself, or :func:`trailing_window`."""
    window_lead(window, ds)  # an unknown window fails here
    return trailing_window(result, ds, n_ref) if window == "trailing" else result
