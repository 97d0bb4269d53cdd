"""A literal, loop-by-loop transcription of OpenSeqSLAM (0-based), used as the oracle for the
vectorised matcher. Slow by design: no vectorisation beyond one trajectory at a time.

``window="centred"`` is ``matlab/doFindMatches.m`` of OpenSLAM-org/openslam_openseqslam @ 1ff633b
(``n_start = N - ds/2``, ``match = min_idx + ds/2``, ``N = ds/2+1 … size(DD,2)-ds/2`` 1-based);
``window="trailing"`` is the same code with the ICRA 2012 paper's sequence ``T - ds … T``
(openslam_openseqslam issue #1): ``n_start = N - ds``, ``match = min_idx + ds``, ``N = ds+1 …
size(DD,2)``. Matches past the last reference are clipped to it, as vprbench reports them."""
from __future__ import annotations

import math

import numpy as np


def oracle_contrast_enhance(D: np.ndarray, R: int) -> np.ndarray:
    n_ref = D.shape[0]
    DD = np.zeros(D.shape, np.float64)
    for i in range(n_ref):
        a = max(0, i - R // 2)
        b = min(n_ref - 1, i + R // 2)
        for q in range(D.shape[1]):
            v = D[a : b + 1, q].astype(np.float64)
            mean = sum(v) / len(v)
            var = sum((x - mean) ** 2 for x in v) / max(len(v) - 1, 1)
            std = math.sqrt(var)
            DD[i, q] = (D[i, q] - mean) / std if std > 1e-12 * (1 + abs(mean)) else 0.0
    return DD - DD.min()


def oracle_seqslam(D: np.ndarray, *, R=10, ds=10, vmin=0.8, vmax=1.2, vstep=0.1, r_window=10, enhance=True,
                   window="centred"):
    n_ref, n_q = D.shape
    DD = oracle_contrast_enhance(D, R) if enhance else D.astype(np.float64)
    ds = ds + ds % 2
    # OpenSeqSLAM: move = move_min:move_max with move_min = vmin·ds, i.e. every integer trajectory
    # length from floor(vmin·ds) to floor(vmax·ds) (vstep is not used by OpenSeqSLAM).
    moves = list(range(math.floor(vmin * ds + 1e-9), math.floor(vmax * ds + 1e-9) + 1))
    best = np.full(n_q, -1)
    conf = np.full(n_q, np.nan)
    lead = ds if window == "trailing" else ds // 2  # the query's place in its sequence
    for n in range(lead, n_q - (ds - lead)):
        score = np.full(n_ref + 1, np.inf)  # start rows 0..n_ref, the last one is the +inf row
        for s in range(n_ref + 1):
            for m in moves:
                total = 0.0
                for k in range(ds + 1):
                    r = s + (k * m) // ds
                    total += DD[r, n - lead + k] if r < n_ref else math.inf
                score[s] = min(score[s], total)
        i = int(np.argmin(score))
        lo, hi = max(0, i - r_window // 2), min(n_ref, i + r_window // 2)
        outside = [score[j] for j in range(n_ref + 1) if j < lo or j > hi]
        m2 = min(outside) if outside else math.inf
        ratio = score[i] / m2 if m2 > 0 else 1.0
        if not math.isfinite(score[i]):
            ratio = 1.0
        best[n] = min(i + lead, n_ref - 1)
        conf[n] = 1.0 - min(max(ratio, 0.0), 1.0)
    return best, conf
