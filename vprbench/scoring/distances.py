"""Pairwise descriptor distances ``D[ref, query]`` (lower = more similar), computed in blocks.

torch (and, for ``l1``, numba) is imported when a distance is computed, so that importing the
metric names stays cheap. ``l1`` on the CPU runs the compiled kernel of :mod:`.l1_kernel`: the
bytes of ``torch.cdist(p=1) / D``, many times faster (``docs/large-datasets.md``, Speed of the
matchers); ``l2`` and ``cosine`` are matrix products (BLAS).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

from vprbench.errors import ConfigError

#: The distance metrics a method may declare (:attr:`vprbench.Method.metric`).
METRICS = ("l1", "l2", "cosine")


def pairwise_distances(ref: np.ndarray, query: np.ndarray, metric: str, *, block: int = 1024) -> np.ndarray:
    """Distance matrix between reference and query descriptors.

    Args:
        ref: ``(N_ref, D)`` float descriptors.
        query: ``(N_query, D)`` float descriptors.
        metric: ``"l1"`` — mean absolute difference (SeqSLAM's SAD divided by ``D``);
            ``"l2"`` — Euclidean distance; ``"cosine"`` — ``1 - cos(angle)`` in [0, 2].
        block: queries per block (bounds memory at ``N_ref × block`` floats per step).

    Returns:
        ``(N_ref, N_query)`` float32.
    """
    import torch

    if metric not in METRICS:
        raise ConfigError(f"unknown distance metric {metric!r}; use one of {', '.join(METRICS)}")
    if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
        raise ValueError(f"descriptor shapes do not match: ref {ref.shape}, query {query.shape}")
    if metric == "l1" and l1_kernel_enabled():
        from vprbench.scoring.compiled import kernel_threads
        from vprbench.scoring.l1_kernel import l1_mean

        # One call for every query: the kernel needs no temporaries, and its bytes do not depend on the blocks.
        return l1_mean(ref, query, threads=kernel_threads())
    r = torch.from_numpy(np.ascontiguousarray(ref, dtype=np.float32))
    q_all = torch.from_numpy(np.ascontiguousarray(query, dtype=np.float32))
    if metric == "cosine":
        r = torch.nn.functional.normalize(r, dim=1)
        q_all = torch.nn.functional.normalize(q_all, dim=1)
    out = np.empty((len(ref), len(query)), np.float32)
    with torch.no_grad():
        for start in range(0, len(query), block):
            out[:, start : start + block] = distance_block(r, q_all[start : start + block], metric).numpy()
    return out


def distance_block(r: torch.Tensor, q: torch.Tensor, metric: str) -> torch.Tensor:
    """``D[ref, query]`` for float32 tensors on any device (cosine: rows already unit-normalised).

    Args:
        r: ``(N_ref, D)``; q: ``(n, D)``.

    Returns:
        ``(N_ref, n)`` float32 tensor on ``r``'s device. A matrix product's rounding depends on its
        shape, so the same query block gives the same bytes as :func:`pairwise_distances`.
    """
    import torch

    if metric == "l1":
        if r.device.type == "cpu" and l1_kernel_enabled():
            from vprbench.scoring.compiled import kernel_threads
            from vprbench.scoring.l1_kernel import l1_mean

            return torch.from_numpy(l1_mean(r.numpy(), q.numpy(), threads=kernel_threads()))
        return torch.cdist(r, q, p=1.0) / r.shape[1]
    if metric == "l2":
        # ||r||² + ||q||² − 2 r·q: a matrix product, clamped against round-off below zero.
        return (squared_norms(r) + (q * q).sum(1)[None, :] - 2.0 * (r @ q.T)).clamp_(min=0).sqrt_()
    return 1.0 - r @ q.T


#: Reference rows squared at a time by :func:`squared_norms` on the CPU (its temporary: this many
#: rows × D floats, 64 MiB at 4096-D, where the whole ``r * r`` of a 27,592-frame route is 452 MB).
NORM_ROWS = 4096


def squared_norms(r: torch.Tensor) -> torch.Tensor:
    """``(N, 1)`` sum of squares of each row of ``r`` ``(N, D)``: ``(r * r).sum(1, keepdim=True)``'s
    bytes — each row is reduced on its own, so :data:`NORM_ROWS` rows at a time give the same sums
    (tested) — on the CPU in blocks of that many rows; on another device at once."""
    import torch

    if r.device.type != "cpu" or len(r) <= NORM_ROWS:
        return (r * r).sum(1, keepdim=True)
    return torch.cat([(b * b).sum(1, keepdim=True) for b in r.split(NORM_ROWS)])


def l1_kernel_enabled() -> bool:
    """True where ``l1`` runs the compiled kernel (numba importable, ``VPRBENCH_KERNELS`` not ``0``)."""
    from vprbench.scoring.compiled import numba_available

    return numba_available()
