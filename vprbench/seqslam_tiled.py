"""SeqSLAM in bounded memory: query chunks streamed through a slab, never an N_ref × N_query matrix.

:func:`seqslam_from_descriptors` returns the same :class:`~vprbench.matching.MatchResult` as
``seqslam(pairwise_distances(ref, query, metric), config)`` — bit for bit on CPU — while holding
only a few ``N_ref × chunk`` buffers beyond the descriptors:

1. Pass 1 (last chunk first): for every chunk of ``chunk`` queries, compute those columns of ``D``
   and their local contrast (:func:`~vprbench.matching.local_contrast`: a column depends on itself
   alone) and keep their minimum. :func:`~vprbench.matching.contrast_enhance` shifts the whole
   matrix by the global minimum, and the confidence is a ratio of sums of shifted values, so the
   shift must be known before any sum is taken. The first ``keep`` chunks' contrast stays in memory.
2. Pass 2 (first chunk first): the same chunks — kept or computed again — shifted by that minimum,
   into a slab of ``chunk + ds`` columns (the last ``ds`` columns of the previous chunk stay: a
   sequence spans ``ds + 1`` queries); :func:`~vprbench.matching.sequence_search` scores every
   query whose sequence lies in the slab.

So ``D`` and its enhancement are computed twice, except the ``keep`` chunks the memory budget
holds (``plan``: at least one, which costs no extra peak; all of them for small inputs). The default chunk
is 1024 queries, :func:`~vprbench.distances.pairwise_distances`' own block, because a matrix
product's rounding depends on its shape: the same blocks give the dense path's bytes (a smaller
chunk still does for ``l1``; for ``l2``/``cosine`` it changes distances at float32 rounding).

Memory model (bytes; :func:`estimate_bytes`): the slab ``4·(N_ref + pad)·(chunk + ds)`` plus the
largest of the distance temporaries (``4·k·N_ref·chunk``, k = 4 for l2, 3 for l1/cosine), one
chunk of ``D`` with the contrast's float64 column block, and the search's ``8·(N_ref + 1)·block``.
It grows with N_ref and never with N_query: 30000 references at chunk 1024 need about 0.65 GB;
:func:`plan` spends what is left of 80% of ``memory_mb`` on kept chunks (``keep``), never more.

A torch device (``device="cuda"``) runs the same steps with torch: distances, enhancement and
search stay on the device and only per-query results come back. Torch on CPU equals the NumPy path
bit for bit; on a GPU the matrix products and the float64 cumulative sums round differently, so
the device is part of a result's identity (as the design's invariant 4 says).
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np

from .errors import ConfigError
from .matching import MatchResult, SeqSLAMConfig, local_contrast, ratio_confidence, sequence_search

CHUNK = 1024  # pairwise_distances' query block: the same blocks give the dense path's bytes
DEFAULT_MEMORY_MB = 1024
# N_ref × chunk float32 buffers alive while one chunk of D is computed (the result included).
_DIST_BUFFERS = {"l1": 3, "l2": 4, "cosine": 3, None: 1}
_CONTRAST_BLOCK = 64  # columns per float64 block in local_contrast (its default)


def estimate_bytes(n_ref: int, config: SeqSLAMConfig, chunk: int, search_block: int, metric: str | None = None) -> int:
    """Peak extra memory of :func:`seqslam_tiled` in bytes (module docstring); ``metric=None``: views of a D."""
    pad = int(config.moves().max()) + 1
    slab = 4 * (n_ref + pad) * (chunk + config.even_ds)
    dist = 4 * _DIST_BUFFERS[metric] * n_ref * chunk
    contrast = 4 * n_ref * chunk + 8 * 8 * (n_ref + 1) * min(_CONTRAST_BLOCK, chunk)
    search = 8 * (n_ref + 1) * search_block
    return slab + max(dist, contrast, search)


def plan(n_ref: int, config: SeqSLAMConfig | None = None, *, memory_mb: float = DEFAULT_MEMORY_MB,
         metric: str | None = None, torch_device: bool = False, n_query: int | None = None) -> dict[str, int]:
    """The largest chunk (1024, 512, … 8 queries) whose estimate fits ``memory_mb`` MiB.

    Returns ``{"chunk", "search_block", "keep", "bytes"}``. The NumPy search keeps
    ``config.block_size`` (256: its cache-friendly width); a torch device searches a whole chunk at
    once. ``keep``: pass-1 chunks held for pass 2 within 80% of the budget (at least 1; with
    ``n_query``, at most the number of chunks).

    Raises:
        ConfigError: not even 8 queries at a time fit (names the memory needed).
    """
    config = config or SeqSLAMConfig()
    for chunk in (1024, 512, 256, 128, 64, 32, 16, 8):
        block = max(chunk, config.block_size) if torch_device else min(chunk, config.block_size)
        need = estimate_bytes(n_ref, config, chunk, block, metric)
        if need <= memory_mb * 2**20:
            one = 4 * n_ref * chunk
            keep = max(1, int((0.8 * memory_mb * 2**20 - need) // one) + 1) if one else 1
            if n_query is not None:
                keep = min(keep, max(1, -(-n_query // chunk)))
            return {"chunk": chunk, "search_block": block, "keep": keep, "bytes": need + (keep - 1) * one}
    need = estimate_bytes(n_ref, config, 8, 8, metric) / 2**20
    raise ConfigError(f"memory_mb={memory_mb:g} is too small for SeqSLAM over {n_ref} references: the tiled "
                      f"search needs about {need:.0f} MiB even 8 queries at a time; raise memory_mb")


def seqslam_from_descriptors(ref: np.ndarray, query: np.ndarray, metric: str, config: SeqSLAMConfig | None = None, *,
                             device: Any = "cpu", backend: str = "auto", memory_mb: float = DEFAULT_MEMORY_MB,
                             chunk: int | None = None, info: dict | None = None) -> MatchResult:
    """SeqSLAM on the distances between descriptors, in bounded memory.

    Args:
        ref: ``(N_ref, D)`` and query ``(N_query, D)`` float descriptors.
        metric: ``"l1"``, ``"l2"`` or ``"cosine"`` (as :func:`~vprbench.distances.pairwise_distances`).
        device: where torch runs (``"cpu"``, ``"cuda"``, ``"cuda:1"``, a ``torch.device``).
        backend: ``"numpy"`` (CPU only), ``"torch"``, or ``"auto"`` — NumPy on CPU, torch elsewhere.
        memory_mb: budget for the buffers (MiB, an estimate: :func:`estimate_bytes`); picks the chunk.
        chunk: queries per chunk, overriding the budget (1024 reproduces the dense path's bytes).
        info: if given, filled with the chunk, search block, memory estimate and phase seconds.

    Returns:
        Equal to ``seqslam(pairwise_distances(ref, query, metric), config)`` (bit for bit on CPU
        with ``chunk=1024``, the default wherever the budget allows it).
    """
    import torch

    from .distances import distance_block, pairwise_distances
    from .method import METRICS

    if metric not in METRICS:
        raise ConfigError(f"unknown distance metric {metric!r}; use one of {', '.join(METRICS)}")
    if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
        raise ValueError(f"descriptor shapes do not match: ref {ref.shape}, query {query.shape}")
    config = config or SeqSLAMConfig()
    dev = torch.device(device)
    if backend == "auto":
        backend = "numpy" if dev.type == "cpu" else "torch"
    if backend not in ("numpy", "torch"):
        raise ValueError(f"unknown backend {backend!r}; use 'auto', 'numpy' or 'torch'")
    if backend == "numpy" and dev.type != "cpu":
        raise ValueError(f"backend='numpy' runs on the CPU, not on {dev}; use backend='torch'")
    p = plan(len(ref), config, memory_mb=memory_mb, metric=metric, torch_device=backend == "torch", n_query=len(query))
    if chunk is not None:
        block = max(chunk, config.block_size) if backend == "torch" else config.block_size
        p = {"chunk": int(chunk), "search_block": block, "keep": 1,
             "bytes": estimate_bytes(len(ref), config, int(chunk), block, metric)}
    if backend == "numpy":
        def columns(a: int, b: int) -> np.ndarray:
            return pairwise_distances(ref, query[a:b], metric)
        run_device = None
    else:
        r = torch.from_numpy(np.ascontiguousarray(ref, dtype=np.float32)).to(dev)
        q = torch.from_numpy(np.ascontiguousarray(query, dtype=np.float32)).to(dev)
        if metric == "cosine":
            r = torch.nn.functional.normalize(r, dim=1)
            q = torch.nn.functional.normalize(q, dim=1)

        def columns(a: int, b: int):
            return distance_block(r, q[a:b], metric)
        run_device = dev
    if info is not None:
        info.update(backend=backend, device=str(dev), estimated_bytes=p["bytes"])
    with torch.no_grad():
        return seqslam_tiled(columns, len(ref), len(query), config, chunk=p["chunk"], keep=p["keep"],
                             search_block=p["search_block"], device=run_device, info=info)


def seqslam_from_matrix(D: np.ndarray, config: SeqSLAMConfig | None = None, *, chunk: int = CHUNK, keep: int = 1,
                        device: Any = None, info: dict | None = None) -> MatchResult:
    """SeqSLAM on a held or memory-mapped ``D[ref, query]`` without its enhanced copy.

    Equal to ``seqslam(D, config)`` bit for bit with ``device=None`` (NumPy) or a CPU torch device.
    """
    if device is None:
        return seqslam_tiled(lambda a, b: D[:, a:b], D.shape[0], D.shape[1], config, chunk=chunk, keep=keep, info=info)
    import torch

    dev = torch.device(device)

    def columns(a: int, b: int):
        return torch.from_numpy(np.ascontiguousarray(D[:, a:b])).to(dev)
    with torch.no_grad():
        return seqslam_tiled(columns, D.shape[0], D.shape[1], config, chunk=chunk, keep=keep,
                             search_block=max(chunk, (config or SeqSLAMConfig()).block_size), device=dev, info=info)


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
    ops = _NumpyOps() if device is None else _TorchOps(device)
    ds = config.even_ds
    half = ds // 2
    pad = int(config.moves().max()) + 1
    cfg = dataclasses.replace(config, block_size=int(search_block or config.block_size))
    best = np.full(n_query, -1, np.int64)
    conf = np.full(n_query, np.nan)
    seconds = {"pass1": 0.0, "columns": 0.0, "search": 0.0}
    if info is not None:
        info.update(chunk=chunk, search_block=cfg.block_size, passes=2 if config.enhance else 1, seconds=seconds,
                    recomputed_chunks=0)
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
    shift = None  # the global minimum of the local contrast (contrast_enhance's DD -= DD.min())
    kept: dict[int, Any] = {}  # chunk number → its local contrast (pass 1), used by pass 2
    if config.enhance and n_ref > 0:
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
        del scratch
    ops.sync()
    seconds["pass1"] = time.perf_counter() - t0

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
    return MatchResult(best, conf)


class _NumpyOps:
    """The slab operations with NumPy (the dense path's own functions on column ranges)."""

    def empty(self, shape):
        return np.empty(shape, np.float32)

    def full(self, shape, value):
        return np.full(shape, value, np.float32)

    def contrast(self, d, window, out):
        return local_contrast(d, window, out=out)

    def minimum(self, x):
        return x.min()  # a float32 scalar, as contrast_enhance's finite.min()

    def smaller(self, a, b):
        return min(a, b)

    def subtract(self, x, m):
        x -= m

    def copy(self, dst, src):
        dst[...] = src

    def move_left(self, slab, rows, lo, hi):
        slab[:rows, : hi - lo] = slab[:rows, lo:hi]  # NumPy buffers overlapping copies

    def search(self, view, n_ref, cfg):
        res = sequence_search(view, n_ref, cfg)
        return res.best_ref, res.confidence

    def sync(self):
        pass  # NumPy is synchronous


class _TorchOps:
    """The same operations with torch on ``device`` (same formulas, same order of operations)."""

    def __init__(self, device):
        import torch

        self.torch = torch
        self.device = torch.device(device)

    def empty(self, shape):
        return self.torch.empty(shape, dtype=self.torch.float32, device=self.device)

    def full(self, shape, value):
        return self.torch.full(shape, float(value), dtype=self.torch.float32, device=self.device)

    def contrast(self, d, window, out):
        return local_contrast_torch(d, window, out=out)

    def minimum(self, x):
        return x.min()

    def smaller(self, a, b):
        return self.torch.minimum(a, b)

    def subtract(self, x, m):
        x.sub_(m)

    def copy(self, dst, src):
        dst.copy_(src)

    def move_left(self, slab, rows, lo, hi):
        slab[:rows, : hi - lo] = slab[:rows, lo:hi].clone()  # torch refuses overlapping copies

    def search(self, view, n_ref, cfg):
        return sequence_search_torch(view, n_ref, cfg)

    def sync(self):
        if self.device.type == "cuda":
            self.torch.cuda.synchronize(self.device)


def local_contrast_torch(D, window: int = 10, *, out, block: int = _CONTRAST_BLOCK):
    """:func:`~vprbench.matching.local_contrast` with torch (float64 sums), written into ``out``."""
    import torch

    n_ref, n_q = D.shape
    dev = D.device
    half = int(window) // 2
    rows = torch.arange(n_ref, device=dev)
    lo = (rows - half).clamp(min=0)
    hi = (rows + half).clamp(max=n_ref - 1) + 1  # exclusive
    count = (hi - lo).to(torch.float64)[:, None]
    zero = torch.zeros((), dtype=torch.float64, device=dev)
    for c0 in range(0, n_q, block):
        d = D[:, c0 : c0 + block].to(torch.float64, copy=True)
        cs = torch.zeros((n_ref + 1, d.shape[1]), dtype=torch.float64, device=dev)
        torch.cumsum(d, dim=0, out=cs[1:])
        mean = (cs[hi] - cs[lo]) / count
        torch.cumsum(d * d, dim=0, out=cs[1:])
        var = (cs[hi] - cs[lo]) - count * mean * mean
        var /= torch.clamp(count - 1, min=1)
        std = var.clamp_(min=0.0).sqrt_()
        d -= mean
        ok = std > 1e-12 * (1 + mean.abs())
        out[:, c0 : c0 + block] = torch.where(ok, d / std, zero)
    return out


def sequence_search_torch(DD, n_ref: int, config: SeqSLAMConfig) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~vprbench.matching.sequence_search` with torch; returns ``(best_ref, confidence)`` arrays."""
    import torch

    n_q = DD.shape[1]
    dev = DD.device
    ds = config.even_ds
    half = ds // 2
    moves = config.moves()
    offsets = ((np.arange(ds + 1)[None, :] * moves[:, None]) // ds).tolist()  # (n_v, ds+1)
    if DD.shape[0] < n_ref + moves.max() + 1:
        raise ValueError("DD needs at least max(offset) + 1 rows of +inf padding")
    n_start = n_ref + 1
    best = np.full(n_q, -1, np.int64)
    conf = np.full(n_q, np.nan)
    centres = np.arange(half, n_q - half)
    rw = int(config.r_window) // 2
    band = torch.arange(-rw, rw + 1, device=dev)[:, None]
    for b0 in range(0, len(centres), max(1, int(config.block_size))):
        cen = centres[b0 : b0 + config.block_size]
        c0 = int(cen[0]) - half
        width = len(cen)
        score = torch.full((n_start, width), float("inf"), dtype=torch.float32, device=dev)
        acc = torch.empty_like(score)
        for off in offsets:
            acc.copy_(DD[off[0] : off[0] + n_start, c0 : c0 + width])
            for k in range(1, ds + 1):
                acc += DD[off[k] : off[k] + n_start, c0 + k : c0 + k + width]
            torch.minimum(score, acc, out=score)
        idx = score.argmin(dim=0)
        cols = torch.arange(width, device=dev)
        min1 = score[idx, cols]
        win = idx[None, :] + band
        valid = (win >= 0) & (win < n_start)
        score[torch.where(valid, win, idx[None, :]), cols.expand_as(win)] = float("inf")
        min2 = score.min(dim=0).values
        idx_np = idx.cpu().numpy()
        best[cen] = np.minimum(idx_np + half, n_ref - 1)
        conf[cen] = ratio_confidence(min1.cpu().numpy().astype(np.float64), min2.cpu().numpy().astype(np.float64))
    return best, conf
