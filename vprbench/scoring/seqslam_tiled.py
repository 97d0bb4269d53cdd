"""SeqSLAM in bounded memory: query chunks streamed through a slab, never an N_ref × N_query matrix.

:func:`seqslam_from_descriptors` returns the same :class:`~vprbench.scoring.matching.MatchResult` as
``seqslam(pairwise_distances(ref, query, metric), config)`` — bit for bit on CPU — while holding
only a few ``N_ref × chunk`` buffers beyond the descriptors:

1. Pass 1 (last chunk first): for every chunk of ``chunk`` queries, compute those columns of ``D``
   and their local contrast (:func:`~vprbench.scoring.matching.local_contrast`: a column depends on itself
   alone) and keep their minimum. :func:`~vprbench.scoring.matching.contrast_enhance` shifts the whole
   matrix by the global minimum, and the confidence is a ratio of sums of shifted values, so the
   shift must be known before any sum is taken. The first ``keep`` chunks' contrast stays in memory.
2. Pass 2 (first chunk first): the same chunks — kept or computed again — shifted by that minimum,
   into a slab of ``chunk + ds`` columns (the last ``ds`` columns of the previous chunk stay: a
   sequence spans ``ds + 1`` queries); :func:`~vprbench.scoring.matching.sequence_search` scores every
   query whose sequence lies in the slab.

So ``D`` and its enhancement are computed twice, except the ``keep`` chunks the memory budget
holds (``plan``: at least one, which costs no extra peak; all of them where the budget allows —
by default half the machine's available memory within a cap, :func:`~.tiled_plan.machine_memory_mb`). The default chunk
is 1024 queries, :func:`~vprbench.scoring.distances.pairwise_distances`' own block, because a matrix
product's rounding depends on its shape: the same blocks give the dense path's bytes (a smaller
chunk still does for ``l1``; for ``l2``/``cosine`` it changes distances at float32 rounding).

The memory model and the budget's choice of chunk are in :mod:`.tiled_plan`; the array operations
(NumPy, torch) in :mod:`.tiled_ops`.
"""
from __future__ import annotations


import dataclasses
import time
from typing import Any, Callable

import numpy as np

from vprbench.errors import ConfigError
from vprbench.scoring.matching import MatchResult, SeqSLAMConfig
from vprbench.scoring.tiled_ops import NumpyOps, TorchOps, local_contrast_torch, sequence_search_torch  # noqa: F401 (re-exported)
from vprbench.scoring.tiled_plan import CHUNK, DEFAULT_MEMORY_MB, estimate_bytes, machine_memory_mb, plan  # noqa: F401 (re-exported)


def seqslam_from_descriptors(ref: np.ndarray, query: np.ndarray, metric: str, config: SeqSLAMConfig | None = None, *,
                             device: Any = "cpu", backend: str = "auto", memory_mb: float | None = None,
                             chunk: int | None = None, info: dict | None = None,
                             tap: Callable[[int, int, np.ndarray], None] | None = None, workers: int = 1) -> MatchResult:
    """SeqSLAM on the distances between descriptors, in bounded memory.

    Args:
        ref: ``(N_ref, D)`` and query ``(N_query, D)`` float descriptors.
        metric: ``"l1"``, ``"l2"`` or ``"cosine"`` (as :func:`~vprbench.scoring.distances.pairwise_distances`).
        device: where torch runs (``"cpu"``, ``"cuda"``, ``"cuda:1"``, a ``torch.device``).
        backend: ``"numpy"`` (CPU only), ``"torch"``, or ``"auto"`` — NumPy on CPU, torch elsewhere.
        memory_mb: budget for the buffers (MiB, an estimate: :func:`estimate_bytes`); picks the chunk
            and how many chunks pass 1 keeps for pass 2. None: :func:`machine_memory_mb`, shared
            by ``workers`` processes scoring cells at once.
        chunk: queries per chunk, overriding the budget (1024 reproduces the dense path's bytes).
        info: if given, filled with the chunk, kept and recomputed chunks, search block, the budget
            and where it came from, the memory estimate and phase seconds.
        tap: NumPy backend only: called as ``tap(a, b, D)`` with every block ``D[:, a:b]``
            ``(N_ref, b - a)`` float32 as it is computed, before SeqSLAM uses it (it must not write
            to it): the single-image ranking takes its neighbours from the same distances
            (:class:`~vprbench.scoring.knn.BlockNeighbours`) instead of computing them again.

    Returns:
        Equal to ``seqslam(pairwise_distances(ref, query, metric), config)`` (bit for bit on CPU
        with ``chunk=1024``, the default wherever the budget allows it).
    """
    import torch

    backend, dev = _backend(ref, query, metric, backend, device)
    config = config or SeqSLAMConfig()
    memory_from = "given"
    if memory_mb is None:
        memory_mb, memory_from = machine_memory_mb(workers=workers)
    p = plan(len(ref), config, memory_mb=memory_mb, metric=metric, torch_device=backend == "torch", n_query=len(query))
    if chunk is not None:
        block = max(chunk, config.block_size) if backend == "torch" else config.block_size
        p = {"chunk": int(chunk), "search_block": block, "keep": 1,
             "bytes": estimate_bytes(len(ref), config, int(chunk), block, metric)}
    columns = _column_source(ref, query, metric, None if backend == "numpy" else dev, tap)
    if info is not None:
        info.update(backend=backend, device=str(dev), estimated_bytes=p["bytes"], memory_mb=float(memory_mb),
                    memory_from=memory_from)
    with torch.no_grad():
        return seqslam_tiled(columns, len(ref), len(query), config, chunk=p["chunk"], keep=p["keep"],
                             search_block=p["search_block"], device=None if backend == "numpy" else dev, info=info)


def _backend(ref: np.ndarray, query: np.ndarray, metric: str, backend: str, device: Any) -> tuple[str, Any]:
    """``(backend, torch.device)`` after checking the metric, the descriptors' shapes and the backend
    (``"auto"``: NumPy on the CPU, torch elsewhere)."""
    import torch

    from vprbench.scoring.distances import METRICS

    if metric not in METRICS:
        raise ConfigError(f"unknown distance metric {metric!r}; use one of {', '.join(METRICS)}")
    if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
        raise ValueError(f"descriptor shapes do not match: ref {ref.shape}, query {query.shape}")
    dev = torch.device(device)
    if backend == "auto":
        backend = "numpy" if dev.type == "cpu" else "torch"
    if backend not in ("numpy", "torch"):
        raise ValueError(f"unknown backend {backend!r}; use 'auto', 'numpy' or 'torch'")
    if backend == "numpy" and dev.type != "cpu":
        raise ValueError(f"backend='numpy' runs on the CPU, not on {dev}; use backend='torch'")
    return backend, dev


def _column_source(ref: np.ndarray, query: np.ndarray, metric: str, dev: Any,
                   tap: Callable[[int, int, np.ndarray], None] | None) -> Callable[[int, int], Any]:
    """``columns(a, b)`` → ``D[:, a:b]``: NumPy distances (``dev`` None; each block shown to ``tap``),
    or torch distances on ``dev`` (cosine on normalised descriptors)."""
    import torch

    from vprbench.scoring.distances import distance_block, pairwise_distances

    if dev is None:
        def columns(a: int, b: int) -> np.ndarray:
            d = pairwise_distances(ref, query[a:b], metric)
            if tap is not None:
                tap(a, b, d)
            return d
        return columns
    r = torch.from_numpy(np.ascontiguousarray(ref, dtype=np.float32)).to(dev)
    q = torch.from_numpy(np.ascontiguousarray(query, dtype=np.float32)).to(dev)
    if metric == "cosine":
        r = torch.nn.functional.normalize(r, dim=1)
        q = torch.nn.functional.normalize(q, dim=1)
    return lambda a, b: distance_block(r, q[a:b], metric)


def seqslam_tiled(columns: Callable[[int, int], Any], n_ref: int, n_query: int, config: SeqSLAMConfig | None = None,
                  *, chunk: int = CHUNK, keep: int = 1, search_block: int | None = None, device: Any = None,
                  info: dict | None = None) -> MatchResult:
    """SeqSLAM on ``D[ref, query]`` handed over one chunk of query columns at a time.

    Args:
        columns: ``columns(a, b)`` returns ``D[:, a:b]``, shape ``(n_ref, b - a)``: a NumPy array
            (``device=None``) or a torch tensor on ``device``. With enhancement it is called for
            every chunk last to first, then first to last for all but the first ``keep`` chunks;
            without, once per chunk, first to last.
        chunk: queries per call; keep: pass-1 chunks held for pass 2 (``keep × n_ref × chunk``
            float32; the first costs no extra peak); search_block: queries per search step (default
            ``config.block_size``). None of the three changes the result.
        device: ``None`` for NumPy, else the torch device the tensors live on.
        info: if given, filled with ``chunk``, ``search_block``, ``passes`` and ``seconds`` per phase.
    """
    config = config or SeqSLAMConfig()
    if chunk < 1:
        raise ValueError(f"chunk={chunk} must be >= 1")
    ops = NumpyOps() if device is None else TorchOps(device)
    ds = config.even_ds
    cfg = dataclasses.replace(config, block_size=int(search_block or config.block_size))
    best = np.full(n_query, -1, np.int64)
    conf = np.full(n_query, np.nan)
    seconds = {"pass1": 0.0, "columns": 0.0, "search": 0.0}
    if info is not None:
        info.update(chunk=chunk, search_block=cfg.block_size, passes=2 if config.enhance else 1, seconds=seconds,
                    recomputed_chunks=0, n_chunks=-(-n_query // chunk),
                    kept_chunks=min(keep, -(-n_query // chunk)) if config.enhance else 0)
    if n_query <= ds:  # no query has ds/2 neighbours on both sides (as the dense search)
        return MatchResult(best, conf)
    chunks = [(a, min(a + chunk, n_query)) for a in range(0, n_query, chunk)]
    width = min(chunk, n_query)

    def get(a: int, b: int):
        d = columns(a, b)
        if tuple(d.shape) != (n_ref, b - a):
            raise ValueError(f"columns({a}, {b}) returned shape {tuple(d.shape)}, expected {(n_ref, b - a)}")
        return d

    t0 = time.perf_counter()
    shift, kept = _pass1(get, ops, chunks, n_ref, width, keep, config) if config.enhance and n_ref > 0 else (None, {})
    ops.sync()
    seconds["pass1"] = time.perf_counter() - t0
    _pass2(get, ops, chunks, n_ref, width, shift, kept, config, cfg, best, conf, seconds, info)
    return MatchResult(best, conf)


def _pass1(get: Callable[[int, int], Any], ops: Any, chunks: list[tuple[int, int]], n_ref: int, width: int,
           keep: int, config: SeqSLAMConfig) -> tuple[Any, dict[int, Any]]:
    """Pass 1, last chunk first: the global minimum of the local contrast (contrast_enhance's
    ``DD -= DD.min()``) and the first ``keep`` chunks' contrast (chunk number → ``(n_ref, b - a)``)."""
    shift = None
    kept: dict[int, Any] = {}
    scratch = ops.empty((n_ref, width)) if len(chunks) > keep else None
    for j in reversed(range(len(chunks))):
        a, b = chunks[j]
        if j < keep:
            scratch = None  # from here on every chunk is kept
            out = kept[j] = ops.empty((n_ref, b - a))
        else:
            out = scratch[:, : b - a]
        m = ops.minimum(ops.contrast(get(a, b), config.contrast_window, out))
        shift = m if shift is None else ops.smaller(shift, m)
    return shift, kept


def _pass2(get: Callable[[int, int], Any], ops: Any, chunks: list[tuple[int, int]], n_ref: int, width: int,
           shift: Any, kept: dict[int, Any], config: SeqSLAMConfig, cfg: SeqSLAMConfig, best: np.ndarray,
           conf: np.ndarray, seconds: dict[str, float], info: dict | None) -> None:
    """Pass 2, first chunk first: each chunk's (enhanced, shifted) columns into a slab of
    ``chunk + ds`` columns, every query whose sequence lies in the slab searched; fills ``best``
    and ``conf`` ``(n_query,)`` in place."""
    ds = config.even_ds
    half = ds // 2
    pad = int(config.moves().max()) + 1
    slab = ops.full((n_ref + pad, width + ds), np.inf)  # rows n_ref… stay +inf (the padding)
    base = filled = 0  # slab column j holds query column base + j; columns 0…filled-1 are valid
    next_c = half  # first query not yet scored
    for j, (a, b) in enumerate(chunks):
        t0 = time.perf_counter()
        drop = next_c - half - base  # columns no sequence still needs
        if drop > 0:
            ops.move_left(slab, n_ref, drop, filled)
            base += drop
            filled -= drop
        dst = slab[:n_ref, filled : filled + b - a]
        if j in kept:
            ops.copy(dst, kept.pop(j))
        elif config.enhance:
            ops.contrast(get(a, b), config.contrast_window, dst)
            if info is not None:
                info["recomputed_chunks"] += 1
        else:
            ops.copy(dst, get(a, b))
        if config.enhance and shift is not None:
            ops.subtract(dst, shift)
        filled += b - a
        ops.sync()
        seconds["columns"] += time.perf_counter() - t0
        stop = base + filled - half  # queries < stop have all ds/2 following columns in the slab
        if stop > next_c:
            t0 = time.perf_counter()
            got_best, got_conf = ops.search(slab[:, next_c - half - base : filled], n_ref, cfg)
            best[next_c:stop] = got_best[half : half + stop - next_c]
            conf[next_c:stop] = got_conf[half : half + stop - next_c]
            next_c = stop
            seconds["search"] += time.perf_counter() - t0
