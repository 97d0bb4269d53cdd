"""Matchers: SeqSLAM sequence matching and single-image nearest neighbour.

Both take a difference matrix ``D[ref, query]`` (lower = more similar) and return, per query, the
best reference index and a confidence (higher = surer); ``-1`` / NaN where a query cannot be
scored (SeqSLAM's first and last ``ds/2`` queries).

SeqSLAM follows OpenSeqSLAM (Milford & Wyeth, ICRA 2012; Sünderhauf et al. 2013), 0-based:

1. :func:`contrast_enhance` — for every reference row ``i``, ``DD[i, q] = (D[i, q] - mean) / std``
   over rows ``max(0, i - R/2) … min(n_ref - 1, i + R/2)`` of the same column (std with ``n - 1``),
   then ``DD -= DD.min()`` so the smallest value is 0.
2. :func:`sequence_search` — for query ``n`` the trajectory covers queries ``n - ds/2 … n + ds/2``;
   for a start reference ``s`` and speed ``v = m / ds`` (``m`` every integer from
   ``floor(v_min·ds)`` to ``floor(v_max·ds)``, as OpenSeqSLAM's ``move_min:move_max``) it visits references ``s + floor(k·m / ds)``, ``k = 0 … ds``; references past the
   end cost ``+inf``. ``score[s] = min_v Σ_k DD[s + floor(k·m/ds), n - ds/2 + k]``.
   The match is ``argmin_s score + ds/2`` (clipped to the last reference), and the ratio
   ``score_min / score_min2`` compares it with the best start outside ``argmin ± R_window/2``.
   Confidence is ``1 - ratio`` ∈ [0, 1].

Vectorised over references and a block of queries at a time: extra memory is one enhanced copy
of ``D`` plus a few ``n_ref × block`` buffers. :mod:`vprbench.scoring.seqslam_tiled` gives the same results
without holding ``D`` or its enhanced copy (query chunks streamed from the descriptors).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vprbench.params import MAX_FRAMES, param
from vprbench.scoring.registry import register_matcher
from vprbench.scoring.seqslam_window import SeqSLAMWindowConfig, in_window

#: Fastest trajectory speed in references per query that a configuration may give (the dataset
#: bounds ``v_max·ds`` more tightly in preflight).
MAX_SPEED = 1e6
#: Most speeds ``speeds = "stepped"`` may try (each is one pass over the references).
MAX_SPEEDS = 100_000


@dataclass
class SeqSLAMConfig:
    """SeqSLAM parameters (OpenSeqSLAM defaults), validated on construction.

    Attributes:
        contrast_window: ``R``, reference rows in the local contrast-enhancement window (± R/2).
        ds: sequence length in queries (made even, as OpenSeqSLAM does).
        v_min, v_max: trajectory speeds in references per query.
        v_step: speed step; used only with ``speeds = "stepped"``.
        speeds: ``"integer"`` (OpenSeqSLAM): every integer trajectory length ``m`` from
            ``floor(v_min·ds)`` to ``floor(v_max·ds)``; ``"stepped"``: ``m = round(v·ds)`` for
            ``v = v_min, v_min + v_step, … ≤ v_max`` (coarser for ``ds > 10``).
        r_window: ``R_window``; starts within ``± R_window/2`` of the best are excluded when looking
            for the second-best score.
        block_size: queries processed at once (memory bound).
        enhance: apply local contrast enhancement (``False`` searches ``D`` directly).
        memory_mb: memory budget (MiB) of the tiled SeqSLAM that scores cells too large for a dense
            ``D`` (:mod:`~vprbench.scoring.tiled_plan`); ``None``: half the memory available when the
            cell starts. It picks chunk sizes only: the numbers are the same at any budget, so it is
            left out of the run's configuration fingerprint (``run.json`` records it apart).

    Raises:
        ConfigError: a value is out of range (names the parameter and the fix).
    """

    contrast_window: int = param(10, ge=1, le=2 * MAX_FRAMES, doc="R: reference rows in the contrast-enhancement window")
    ds: int = param(10, ge=1, le=MAX_FRAMES, doc="sequence length in queries (odd values are made even)")
    v_min: float = param(0.8, gt=0, le=MAX_SPEED, doc="slowest trajectory speed (references per query)")
    v_max: float = param(1.2, gt=0, le=MAX_SPEED, doc="fastest trajectory speed")
    v_step: float = param(0.1, gt=0, le=MAX_SPEED, doc="speed step, for speeds = stepped")
    speeds: Literal["integer", "stepped"] = "integer"
    r_window: int = param(10, ge=0, le=2 * MAX_FRAMES, doc="starts within ±r_window/2 of the best are not second best")
    block_size: int = param(256, ge=1, le=MAX_FRAMES, doc="queries processed at once (memory bound)")
    enhance: bool = True
    memory_mb: int | None = param(None, ge=1, le=2**24, doc="tiled matcher's memory budget in MiB per cell (unset: half the available, at most 2 GiB shared by the --jobs workers)")

    def __post_init__(self) -> None:
        from vprbench.errors import ConfigError
        from vprbench.params import check

        check(self, "matcher")
        if self.v_max < self.v_min:
            raise ConfigError(f"matcher.v_max={self.v_max} is below matcher.v_min={self.v_min}; "
                              "give v_min <= v_max, e.g. --set matcher.v_min=0.8 --set matcher.v_max=1.2")
        if self.speeds == "stepped" and self.n_speeds() > MAX_SPEEDS:
            raise ConfigError(f"matcher.v_step={self.v_step:g} makes {self.n_speeds():,} speeds from v_min={self.v_min:g} "
                              f"to v_max={self.v_max:g}; at most {MAX_SPEEDS:,}: raise v_step, or --set "
                              "matcher.speeds=integer for every trajectory length")
        lo, hi = self._move_span()
        if hi < max(lo, 0):  # counted, not listed: v_max·ds may be far beyond any dataset (preflight bounds it)
            raise ConfigError(f"matcher: no integer trajectory length between v_min·ds={self.v_min * self.even_ds:g} "
                              f"and v_max·ds={self.v_max * self.even_ds:g}; widen v_min..v_max or raise ds")

    def _move_span(self) -> tuple[int, int]:
        eps = 1e-9  # 0.29·100 is 28.999999999999996 in floating point; it means 29
        ds = self.even_ds
        if self.speeds == "integer":
            return math.floor(self.v_min * ds + eps), math.floor(self.v_max * ds + eps)
        return round(self.v_min * ds), round((self.v_min + self.v_step * (self.n_speeds() - 1)) * ds)

    def n_speeds(self) -> int:
        """How many speeds ``speeds = "stepped"`` tries: ``v_min, v_min + v_step, … ≤ v_max``."""
        return int(math.floor((self.v_max - self.v_min) / self.v_step + 1e-9)) + 1

    def max_move(self) -> int:
        """The longest trajectory in references (``max(moves())``, without listing the moves)."""
        return self._move_span()[1]

    def moves(self) -> np.ndarray:
        """Integer trajectory lengths ``m = v·ds`` for every speed (unique, ascending)."""
        ds = self.even_ds
        if self.speeds == "integer":
            lo, hi = self._move_span()
            return np.arange(max(lo, 0), hi + 1, dtype=np.int64)
        speeds = self.v_min + self.v_step * np.arange(self.n_speeds())
        return np.unique(np.round(speeds * ds).astype(np.int64))

    @property
    def even_ds(self) -> int:
        return int(self.ds) + int(self.ds) % 2

    def min_queries(self) -> int:
        """Fewest queries for which SeqSLAM scores at least one (it skips ``ds/2`` at each end)."""
        return self.even_ds + 1


@dataclass
class MatchResult:
    """Per-query matcher output.

    Attributes:
        best_ref: ``(n_query,)`` int64 best reference index, ``-1`` if the query was not scored.
        confidence: ``(n_query,)`` float64, higher = surer, NaN if not scored.
    """

    best_ref: np.ndarray
    confidence: np.ndarray

    @property
    def scored(self) -> np.ndarray:
        return self.best_ref >= 0


def local_contrast(D: np.ndarray, window: int = 10, *, block: int = 64, out: np.ndarray | None = None) -> np.ndarray:
    """Local contrast enhancement along the reference axis (OpenSeqSLAM), without the shift to min 0.

    Every column is computed from that column alone, so any range of columns gives the same float32
    values as the whole matrix (what :mod:`vprbench.scoring.seqslam_tiled` relies on).

    Args:
        D: ``(n_ref, n_query)`` difference matrix.
        window: ``R``; row ``i`` is normalised by the mean/std of rows ``i - R/2 … i + R/2``.
        block: columns converted to float64 at a time.
        out: ``(n_ref, n_query)`` float32 array (a view is fine) to write into; allocated if None.

    Returns:
        ``out``; rows whose window has zero spread are 0.
    """
    n_ref, n_q = D.shape
    if out is None:
        out = np.empty((n_ref, n_q), np.float32)
    if out.dtype == np.float32 and out.strides[-1] == 4 and search_kernel_enabled():
        from vprbench.scoring.compiled import kernel_threads
        from vprbench.scoring.contrast_kernel import local_contrast_kernel

        return local_contrast_kernel(D, window, out, threads=kernel_threads())  # the same bytes, in one pass
    half = int(window) // 2
    rows = np.arange(n_ref)
    lo = np.maximum(0, rows - half)
    hi = np.minimum(n_ref - 1, rows + half) + 1  # exclusive
    count = (hi - lo).astype(np.float64)[:, None]
    for c0 in range(0, n_q, block):
        # float64 window sums from cumulative sums; a narrow column block keeps them small.
        d = D[:, c0 : c0 + block].astype(np.float64)
        cs = np.zeros((n_ref + 1, d.shape[1]))
        np.cumsum(d, axis=0, out=cs[1:])
        mean = (cs[hi] - cs[lo]) / count
        np.cumsum(d * d, axis=0, out=cs[1:])
        var = (cs[hi] - cs[lo]) - count * mean * mean
        var /= np.maximum(count - 1, 1)
        std = np.sqrt(np.maximum(var, 0.0, out=var), out=var)
        d -= mean
        # Zero spread (e.g. a constant column): the row carries no contrast, call it 0.
        ok = std > 1e-12 * (1 + np.abs(mean))
        out[:, c0 : c0 + block] = np.divide(d, std, out=np.zeros_like(d), where=ok)
    return out


def contrast_enhance(D: np.ndarray, window: int = 10, *, block: int = 64, pad_rows: int = 0) -> np.ndarray:
    """Local contrast enhancement along the reference axis (OpenSeqSLAM), then shift to min 0.

    Args:
        D: ``(n_ref, n_query)`` difference matrix.
        window: ``R``; row ``i`` is normalised by the mean/std of rows ``i - R/2 … i + R/2``.
        pad_rows: extra rows of ``+inf`` appended below (used by :func:`sequence_search`).

    Returns:
        ``(n_ref + pad_rows, n_query)`` float32; rows whose window has zero spread become 0.
    """
    n_ref, n_q = D.shape
    out = np.empty((n_ref + pad_rows, n_q), np.float32)
    out[n_ref:] = np.inf
    finite = local_contrast(D, window, block=block, out=out[:n_ref])
    if finite.size:
        finite -= finite.min()
    return out


def sequence_search(DD: np.ndarray, n_ref: int, config: SeqSLAMConfig) -> MatchResult:
    """SeqSLAM trajectory search on an enhanced matrix padded with ``+inf`` rows.

    Args:
        DD: ``(n_ref + pad, n_query)`` from :func:`contrast_enhance` with
            ``pad >= max(moves) + 1`` rows of ``+inf``.
        n_ref: number of real reference rows.
    """
    n_q = DD.shape[1]
    ds = config.even_ds
    half = ds // 2
    moves = config.moves()
    offsets = (np.arange(ds + 1)[None, :] * moves[:, None]) // ds  # (n_v, ds+1)
    if DD.shape[0] < n_ref + offsets.max() + 1:
        raise ValueError("DD needs at least max(offset) + 1 rows of +inf padding")
    n_start = n_ref + 1  # start rows 0..n_ref; row n_ref is the +inf row, as in OpenSeqSLAM
    best = np.full(n_q, -1, np.int64)
    conf = np.full(n_q, np.nan)
    centres = np.arange(half, n_q - half)
    rw = int(config.r_window) // 2
    kernel = DD.dtype == np.float32 and search_kernel_enabled()  # float64 input: NumPy's own casts
    threads = 1
    if kernel and len(centres):
        from vprbench.scoring.compiled import kernel_threads
        from vprbench.scoring.search_kernel import search_block

        threads = kernel_threads()
    for b0 in range(0, len(centres), max(1, int(config.block_size))):
        cen = centres[b0 : b0 + config.block_size]
        c0 = cen[0] - half
        if kernel:  # the same sums in the same order, row by row in cache (search_kernel)
            idx, min1, min2 = search_block(DD, offsets, c0, len(cen), n_start, rw, threads=threads)
        else:
            idx, min1, min2 = _search_block_numpy(DD, offsets, c0, len(cen), n_start, rw)
        best[cen] = np.minimum(idx + half, n_ref - 1)
        conf[cen] = ratio_confidence(min1.astype(np.float64), min2.astype(np.float64))
    return MatchResult(best, conf)


def _search_block_numpy(DD: np.ndarray, offsets: np.ndarray, c0: int, width: int, n_start: int, rw: int):
    """One block of :func:`sequence_search` with NumPy: ``(idx, min1, min2)`` as
    :func:`~vprbench.scoring.search_kernel.search_block` (which gives the same bytes)."""
    ds = offsets.shape[1] - 1
    score = np.full((n_start, width), np.inf, np.float32)
    acc = np.empty((n_start, width), np.float32)
    for off in offsets:
        np.copyto(acc, DD[off[0] : off[0] + n_start, c0 : c0 + width])
        for k in range(1, ds + 1):
            acc += DD[off[k] : off[k] + n_start, c0 + k : c0 + k + width]
        np.minimum(score, acc, out=score)
    idx = np.argmin(score, axis=0)
    cols = np.arange(width)
    min1 = score[idx, cols]
    # Second best: mask the window around the best start, then take the minimum.
    win = idx[None, :] + np.arange(-rw, rw + 1)[:, None]
    valid = (win >= 0) & (win < n_start)
    score[np.where(valid, win, idx[None, :]), np.broadcast_to(cols, win.shape)] = np.inf
    return idx, min1, score.min(axis=0)


def search_kernel_enabled() -> bool:
    """True where :func:`local_contrast` and :func:`sequence_search` run the compiled kernels (same bytes)."""
    from vprbench.scoring.compiled import numba_available

    return numba_available()


def ratio_confidence(min1: np.ndarray, min2: np.ndarray) -> np.ndarray:
    """SeqSLAM's confidence ``1 - min1 / min2`` clipped to [0, 1] (float64; 0 where ``min1`` is inf)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(min2 > 0, min1 / min2, 1.0)
    ratio = np.where(np.isfinite(min1), ratio, 1.0)
    return 1.0 - np.clip(ratio, 0.0, 1.0)


def seqslam(D: np.ndarray, config: SeqSLAMConfig | None = None) -> MatchResult:
    """SeqSLAM on a difference matrix ``D[ref, query]`` (see the module docstring)."""
    config = config or SeqSLAMConfig()
    n_ref = D.shape[0]
    pad = int(config.moves().max()) + 1  # the largest offset is floor(ds·m_max/ds) = m_max
    if config.enhance:
        DD = contrast_enhance(D, config.contrast_window, pad_rows=pad)
    else:
        DD = np.full((n_ref + pad, D.shape[1]), np.inf, np.float32)
        DD[:n_ref] = D
    return sequence_search(DD, n_ref, config)


def single_image(D: np.ndarray, confidence: str = "distance", r_window: int = 10) -> MatchResult:
    """Nearest-neighbour matching per query.

    Args:
        D: ``(n_ref, n_query)``.
        confidence: ``"distance"`` — negative distance to the best reference (VPR-Bench's
            convention); ``"ratio"`` — ``1 - d_best / d_second`` with the second best taken outside
            ``best ± r_window/2``, like SeqSLAM.
    """
    D = np.asarray(D)
    best = np.argmin(D, axis=0).astype(np.int64)
    cols = np.arange(D.shape[1])
    d1 = D[best, cols].astype(np.float64)
    if confidence == "distance":
        return MatchResult(best, -d1)
    if confidence != "ratio":
        raise ValueError(f"unknown single-image confidence {confidence!r}; use 'distance' or 'ratio'")
    masked = D.astype(np.float32, copy=True)
    rw = int(r_window) // 2
    win = best[None, :] + np.arange(-rw, rw + 1)[:, None]
    valid = (win >= 0) & (win < D.shape[0])
    masked[np.where(valid, win, best[None, :]), np.broadcast_to(cols, win.shape)] = np.inf
    d2 = masked.min(axis=0).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d2 > 0, d1 / d2, 1.0)
    return MatchResult(best, 1.0 - np.clip(ratio, 0.0, 1.0))


# The built-in matchers, in row order (vprbench.scoring.registry); ``config``: the cell's
# CellSettings (vprbench.scoring.settings).

@register_matcher("seqslam", title="sequence matching (SeqSLAM)", config=SeqSLAMWindowConfig)
def seqslam_matcher(D: np.ndarray, config) -> MatchResult:
    """:func:`seqslam` with the run's ``matcher.*`` parameters, in the window of ``seqslam.window``."""
    return in_window(seqslam(D, config.matcher), config.config_of("seqslam").window, config.matcher.ds, D.shape[0])


@register_matcher("single", title="single-image matching")
def single_matcher(D: np.ndarray, config) -> MatchResult:
    """:func:`single_image` with the run's ``single_confidence`` and ``matcher.r_window``."""
    return single_image(D, config.single_confidence, config.matcher.r_window)


def top_k(D: np.ndarray, k: int, *, block: int = 256) -> np.ndarray:
    """``(n_query, k)`` reference indices sorted by increasing distance, ties by lowest index.

    The rule every matcher keeps (docs/architecture.md invariant 7): among references at exactly the same
    distance the lowest index comes first — as ``np.argmin`` picks in :func:`single_image` — also
    where the tie straddles the k-th place. ``argpartition`` alone leaves the order of ties to
    its algorithm; here the k-th smallest distance ``t`` of each query is found by partition, every
    reference below ``t`` is taken, and of those at ``t`` the lowest indices fill the rest, then a
    stable sort by distance orders them. ``block`` queries at a time bound the extra memory.
    """
    n_ref, n_q = D.shape
    k = min(int(k), n_ref)
    out = np.empty((n_q, k), np.int64)
    if k == 0:
        return out
    for c0 in range(0, n_q, max(1, int(block))):
        d = np.asarray(D[:, c0 : c0 + block])
        width = d.shape[1]
        if not np.isfinite(d).all() and np.isnan(d).any():  # NaN never compares equal: sort it all
            idx = np.argsort(d, axis=0, kind="stable")[:k].T
        else:
            part = np.argpartition(d, k - 1, axis=0)[:k]  # (k, width)
            kth = np.take_along_axis(d, part, axis=0).max(axis=0)  # the k-th smallest distance
            below = d < kth
            at = d == kth
            room = k - below.sum(axis=0)  # how many of the references at t each query takes
            take = below | (at & (np.cumsum(at, axis=0, dtype=np.int32) <= room))
            cols, rows = np.nonzero(take.T)  # column-major: ascending reference index per query
            idx = rows.reshape(width, k)
        vals = np.take_along_axis(d.T, idx, axis=1)
        out[c0 : c0 + width] = np.take_along_axis(idx, np.argsort(vals, axis=1, kind="stable"), axis=1)
    return out
