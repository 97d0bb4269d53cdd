"""Exact k nearest references per query, without an N_ref × N_query matrix.

:func:`nearest` uses a flat (brute-force, exact) faiss index on the method's metric where
``faiss-cpu`` is installed (``pip install "vprbench[scale]"``): ``IndexFlatL2`` for ``l2``,
``IndexFlatIP`` on unit-normalised descriptors for ``cosine``, ``IndexFlat(d, METRIC_L1)`` for
``l1``. Without faiss (or with ``backend="dense"``) it takes :func:`~vprbench.scoring.matching.top_k` of
:func:`~vprbench.scoring.distances.pairwise_distances` one block of 1024 queries at a time — the dense
path's own blocks, so its indices and distances are the dense path's bytes.

Distances are in :func:`~vprbench.scoring.distances.pairwise_distances`' units (l1: mean absolute
difference; l2: Euclidean; cosine: ``1 - cos``). faiss rounds differently, so its distances equal
the dense ones to float32 rounding and its order equals theirs except between near-ties; exact
ties are ordered by lowest index in both (the rule of :func:`~vprbench.scoring.matching.top_k`),
though a tie that straddles faiss's k-th place may keep a higher index than the dense path's.

:func:`single_image_from_descriptors` rebuilds :func:`~vprbench.scoring.matching.single_image`'s result
from ``2·(r_window // 2) + 2`` neighbours: with that many, at least one lies outside the excluded
window around the best, and the nearest of those is exactly the dense second best.

Memory: the index holds a float32 copy of the references (normalised for cosine); the search
holds ``n_query × k`` results and faiss's own bounded blocks (the dense fallback: ``N_ref × 1024``).
"""
from __future__ import annotations

import numpy as np

from vprbench.errors import ConfigError
from vprbench.scoring.matching import MatchResult, top_k

BLOCK = 1024  # pairwise_distances' query block


def faiss_available() -> bool:
    try:
        import faiss  # noqa: F401
    except ImportError:
        return False
    return True


def nearest(ref: np.ndarray, query: np.ndarray, metric: str, k: int, *, backend: str = "auto",
            block: int = BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest references of every query, nearest first.

    Args:
        ref: ``(N_ref, D)`` and query ``(N_query, D)`` float descriptors.
        metric: ``"l1"``, ``"l2"`` or ``"cosine"``.
        k: neighbours per query (at most ``N_ref``; more are clipped, as :func:`top_k` does).
        backend: ``"auto"`` (faiss if installed), ``"faiss"`` or ``"dense"``.
        block: queries per dense block (fallback only).

    Returns:
        ``(indices, distances)``: ``(N_query, k)`` int64 and ``(N_query, k)`` float32.
    """
    from vprbench.scoring.distances import METRICS

    if metric not in METRICS:
        raise ConfigError(f"unknown distance metric {metric!r}; use one of {', '.join(METRICS)}")
    if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
        raise ValueError(f"descriptor shapes do not match: ref {ref.shape}, query {query.shape}")
    if k < 1:
        raise ValueError(f"k={k} must be >= 1")
    if backend not in ("auto", "faiss", "dense"):
        raise ValueError(f"unknown backend {backend!r}; use 'auto', 'faiss' or 'dense'")
    k = min(int(k), len(ref))
    if backend == "faiss" and not faiss_available():
        raise ConfigError('faiss is not installed; pip install "vprbench[scale]" (faiss-cpu) or use backend="dense"')
    if backend != "dense" and faiss_available() and len(ref) > 0:
        found = _faiss_nearest(ref, query, metric, k)
        if found is not None:
            return found
    return _dense_nearest(ref, query, metric, k, block)


def neighbours_needed(confidence: str, r_window: int, ranks: int, exclude: list[np.ndarray] | None = None) -> int:
    """How many nearest references :func:`single_image_from_neighbours` needs per query."""
    if confidence not in ("distance", "ratio"):
        raise ValueError(f"unknown single-image confidence {confidence!r}; use 'distance' or 'ratio'")
    rw = int(r_window) // 2
    extra = max((len(e) for e in exclude), default=0) if exclude is not None else 0
    return max(ranks, 2 * rw + 2 if confidence == "ratio" else 1) + extra


def single_image_from_descriptors(ref: np.ndarray, query: np.ndarray, metric: str, confidence: str = "distance",
                                  r_window: int = 10, *, ranks: int = 5, backend: str = "auto",
                                  exclude: list[np.ndarray] | None = None) -> tuple[MatchResult, np.ndarray]:
    """:func:`~vprbench.scoring.matching.single_image` and :func:`~vprbench.scoring.matching.top_k` from a k-NN search.

    Args:
        exclude: per query, references that are no candidates (soft ground truth under
            ``metrics.soft_ground_truth = "mask"``): as if their distance were ``+inf`` in ``D``.

    Returns:
        ``(MatchResult, ranked)``: the single-image result (as ``single_image(D, confidence,
        r_window)``) and ``ranked``, ``(N_query, ranks)`` indices (as ``top_k(D, ranks)``).
    """
    need = neighbours_needed(confidence, r_window, ranks, exclude)
    idx, dist = nearest(ref, query, metric, need, backend=backend)
    return single_image_from_neighbours(idx, dist, confidence, r_window, ranks=ranks, exclude=exclude)


def single_image_from_neighbours(idx: np.ndarray, dist: np.ndarray, confidence: str = "distance", r_window: int = 10,
                                 *, ranks: int = 5, exclude: list[np.ndarray] | None = None
                                 ) -> tuple[MatchResult, np.ndarray]:
    """:func:`single_image_from_descriptors` from its neighbours ``(idx, dist)``, ``(N_query, k)``
    nearest first (``k`` at least :func:`neighbours_needed`, as :func:`nearest` returns them)."""
    rw = int(r_window) // 2
    extra = max((len(e) for e in exclude), default=0) if exclude is not None else 0
    if extra:  # excluded references move to the end, at +inf; the rest keep (distance, index) order
        for q, e in enumerate(exclude):
            if len(e):
                dist[q, np.isin(idx[q], e)] = np.inf
        idx, dist = _by_distance_then_index(idx, dist)
    best = idx[:, 0].astype(np.int64)
    d1 = dist[:, 0].astype(np.float64)
    ranked = idx[:, :ranks]
    if confidence == "distance":
        return MatchResult(best, -d1), ranked
    outside = np.abs(idx - best[:, None]) > rw
    # The nearest neighbour outside best ± rw (there is one whenever N_ref > 2·rw + 1).
    d2 = np.where(outside, dist, np.float32(np.inf)).min(axis=1).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d2 > 0, d1 / d2, 1.0)
    return MatchResult(best, 1.0 - np.clip(ratio, 0.0, 1.0)), ranked


class BlockNeighbours:
    """The dense fallback of :func:`nearest` one block of :data:`BLOCK` queries at a time, from
    blocks of ``D`` handed in by whoever computes them (the tiled SeqSLAM's first pass computes
    the same blocks: the ranking then needs no distance of its own).

    ``add(a, b, D)`` takes ``D[:, a:b]`` ``(N_ref, b - a)``; only the blocks
    ``[a, min(a + BLOCK, N_query))`` with ``a`` a multiple of :data:`BLOCK` are used (the blocks
    whose distances are the dense path's bytes for every metric), once each. :meth:`result`
    computes what no ``add`` gave and returns ``(idx, dist)`` as :func:`nearest` with
    ``backend="dense"`` does, byte for byte.
    """

    def __init__(self, n_ref: int, n_query: int, k: int) -> None:
        self.n_query, self.k = int(n_query), min(int(k), int(n_ref))
        self.idx = np.empty((self.n_query, self.k), np.int64)
        self.dist = np.empty((self.n_query, self.k), np.float32)
        self.done: set[int] = set()
        self.shared = 0  # blocks taken from add()

    def add(self, a: int, b: int, D: np.ndarray) -> None:
        if a % BLOCK or b != min(a + BLOCK, self.n_query) or a in self.done or not isinstance(D, np.ndarray):
            return
        self._block(a, D)
        self.shared += 1

    def _block(self, a: int, D: np.ndarray) -> None:
        got = top_k(D, self.k)  # (n, k)
        self.idx[a : a + len(got)] = got
        self.dist[a : a + len(got)] = np.take_along_axis(D, got.T, axis=0).T
        self.done.add(a)

    def result(self, ref: np.ndarray, query: np.ndarray, metric: str) -> tuple[np.ndarray, np.ndarray]:
        from vprbench.scoring.distances import pairwise_distances

        for a in range(0, self.n_query, BLOCK):
            if a not in self.done:
                self._block(a, pairwise_distances(ref, query[a : a + BLOCK], metric))
        return self.idx, self.dist


def _dense_nearest(ref, query, metric, k, block):
    from vprbench.scoring.distances import pairwise_distances

    if block == BLOCK:
        return BlockNeighbours(len(ref), len(query), k).result(ref, query, metric)
    idx = np.empty((len(query), k), np.int64)
    dist = np.empty((len(query), k), np.float32)
    for a in range(0, len(query), block):
        D = pairwise_distances(ref, query[a : a + block], metric)
        got = top_k(D, k)  # (n, k)
        idx[a : a + len(got)] = got
        dist[a : a + len(got)] = np.take_along_axis(D, got.T, axis=0).T
    return idx, dist


def _faiss_nearest(ref, query, metric, k):
    """faiss flat index search, or None where this faiss build lacks the metric (then: dense)."""
    import faiss

    r = np.ascontiguousarray(ref, dtype=np.float32)
    q = np.ascontiguousarray(query, dtype=np.float32)
    dim = r.shape[1]
    if metric == "l2":
        index = faiss.IndexFlatL2(dim)
    elif metric == "cosine":
        # torch.nn.functional.normalize's rule: x / max(||x||, 1e-12), as pairwise_distances.
        r = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
        q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
        index = faiss.IndexFlatIP(dim)
    else:
        if not hasattr(faiss, "METRIC_L1"):
            return None
        try:
            index = faiss.IndexFlat(dim, faiss.METRIC_L1)
        except (TypeError, RuntimeError):
            return None
    index.add(np.ascontiguousarray(r, dtype=np.float32))
    scores, idx = index.search(np.ascontiguousarray(q, dtype=np.float32), k)
    if metric == "l2":
        dist = np.sqrt(np.maximum(scores, 0.0))  # faiss gives squared distances
    elif metric == "cosine":
        dist = 1.0 - scores
    else:
        dist = scores / dim  # faiss gives the sum of absolute differences
    # faiss leaves the order of equal distances to its heap: lowest index first, as everywhere
    return _by_distance_then_index(idx.astype(np.int64), dist.astype(np.float32))


def _by_distance_then_index(idx: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row of ``(idx, dist)`` sorted by distance, equal distances by lowest index."""
    order = np.lexsort((idx, dist), axis=-1)
    return np.take_along_axis(idx, order, axis=1), np.take_along_axis(dist, order, axis=1)
