"""Pairwise descriptor distances ``D[ref, query]`` (lower = more similar), computed in blocks."""
from __future__ import annotations

import numpy as np
import torch

from .errors import ConfigError
from .method import METRICS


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
    if metric not in METRICS:
        raise ConfigError(f"unknown distance metric {metric!r}; use one of {', '.join(METRICS)}")
    if ref.ndim != 2 or query.ndim != 2 or ref.shape[1] != query.shape[1]:
        raise ValueError(f"descriptor shapes do not match: ref {ref.shape}, query {query.shape}")
    r = torch.from_numpy(np.ascontiguousarray(ref, dtype=np.float32))
    q_all = torch.from_numpy(np.ascontiguousarray(query, dtype=np.float32))
    if metric == "cosine":
        r = torch.nn.functional.normalize(r, dim=1)
        q_all = torch.nn.functional.normalize(q_all, dim=1)
    out = np.empty((len(ref), len(query)), np.float32)
    with torch.no_grad():
        for start in range(0, len(query), block):
            q = q_all[start : start + block]
            if metric == "l1":
                d = torch.cdist(r, q, p=1.0) / r.shape[1]
            elif metric == "l2":
                # ||r||² + ||q||² − 2 r·q: a matrix product, clamped against round-off below zero.
                d = ((r * r).sum(1, keepdim=True) + (q * q).sum(1)[None, :] - 2.0 * (r @ q.T)).clamp_(min=0).sqrt_()
            else:
                d = 1.0 - r @ q.T
            out[:, start : start + block] = d.numpy()
    return out
