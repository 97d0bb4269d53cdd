"""Training-free sequence descriptors: each frame's descriptor replaced by one that summarises the
frames around it in the traversal (Garg, Harwood & Milford, *Delta Descriptors*, RA-L 2020).

Both operate per descriptor dimension along the frame axis of one condition's ``(N, D)`` sequence,
as the authors' ``performOps`` (oravus/DeltaDescriptors ``src/ops.py`` @ ``04a226a``): a 1-D
convolution of length ``L`` in NumPy's ``"same"`` mode (zero padding, the output aligned with
frame ``i`` at the kernel's centre, ``(L-1)//2`` frames of look-back for the flipped kernel).

* :func:`smooth_descriptors` — the moving average ``ones(L) / L``.
* :func:`delta_descriptors` — the difference of the mean of the next ``L/2`` frames and the mean of
  the previous ``L/2``: kernel ``v = -1/(L/2)`` with its first ``L/2`` entries negated, which
  ``np.convolve`` flips; a row whose delta sums to exactly zero is replaced by the raw descriptor
  (the authors' "forced fix for zero-sum delta descs").

The matchers ``delta`` and ``smooth`` (``--matchers seqslam,single,delta,smooth``) compare the
sequence descriptors of every frame by cosine distance (the authors' ``cdist(..., "cosine")``) and
take each query's nearest reference; ``--set delta.window=L`` sets the span.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vprbench.params import MAX_FRAMES, param
from vprbench.scoring.matching import MatchResult, single_image
from vprbench.scoring.registry import register_matcher

#: The authors' default sequential span (``--seqLength``), in frames.
DEFAULT_WINDOW = 16


def _same_convolution(X: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``np.convolve(X[:, j], kernel, "same")`` for every column ``j`` of ``(N, D)`` ``X``, float64.

    The full convolution has ``N + L - 1`` rows; ``"same"`` keeps ``N`` of them starting at
    ``(L - 1) // 2`` (NumPy's definition for ``L <= N``, which :func:`_check` ensures)."""
    X = np.asarray(X, dtype=np.float64)
    n, L = len(X), len(kernel)
    full = np.zeros((n + L - 1, X.shape[1]))
    for k, w in enumerate(kernel):  # L shifted adds: the column loop of the authors' code, vectorised
        full[k:k + n] += w * X
    start = (L - 1) // 2
    return full[start:start + n]


def _check(X: np.ndarray, window: int) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"sequence descriptors need an (N, D) sequence, got shape {X.shape}")
    if int(window) < 2:
        raise ValueError(f"window must be at least 2 frames, got {window}")
    if int(window) > len(X):
        raise ValueError(f"window of {window} frames is longer than the sequence ({len(X)} frames)")
    return X


def smooth_descriptors(X: np.ndarray, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """``(N, D)`` moving average of ``(N, D)`` descriptors over ``window`` frames (float32)."""
    X = _check(X, window)
    L = int(window)
    return _same_convolution(X, np.ones(L) / float(L)).astype(np.float32)


def delta_kernel(window: int) -> np.ndarray:
    """The authors' kernel: ``-1/(L/2)`` everywhere, its first ``L // 2`` entries negated."""
    L = int(window)
    v = -np.ones(L) / (L / 2.0)
    v[: L // 2] *= -1
    return v


def delta_descriptors(X: np.ndarray, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """``(N, D)`` Delta Descriptors of an ``(N, D)`` traversal (float32); a row whose delta sums to
    zero keeps its raw descriptor, as the authors' code does."""
    X = _check(X, window)
    out = _same_convolution(X, delta_kernel(window))
    zero = out.sum(axis=1) == 0
    out[zero] = np.asarray(X, dtype=np.float64)[zero]
    return out.astype(np.float32)


@dataclass
class SequenceWindowConfig:
    """Parameters of a sequence-descriptor matcher (``--set delta.window=N``, ``--set smooth.window=N``).

    Attributes:
        window: ``L``, frames each sequence descriptor spans (the authors' ``--seqLength``, 16).
    """

    window: int = param(DEFAULT_WINDOW, ge=2, le=MAX_FRAMES, doc="frames each sequence descriptor spans (L)")


@register_matcher("delta", title="Delta Descriptors (cosine nearest neighbour)", default=False,
                  config=SequenceWindowConfig, transform=lambda X, c: delta_descriptors(X, c.window),
                  distance="cosine")
def delta_match(D: np.ndarray, settings) -> MatchResult:
    """Each query's nearest reference by cosine distance of Delta Descriptors (the authors'
    ``cdist(..., "cosine")`` and ``argmin``), with the single-image confidence of the run."""
    return single_image(D, settings.single_confidence, settings.matcher.r_window)


@register_matcher("smooth", title="smoothed descriptors (cosine nearest neighbour)", default=False,
                  config=SequenceWindowConfig, transform=lambda X, c: smooth_descriptors(X, c.window),
                  distance="cosine")
def smooth_match(D: np.ndarray, settings) -> MatchResult:
    """Each query's nearest reference by cosine distance of moving-average descriptors (the
    authors' ``smooth``, the plain sequence baseline), with the run's single-image confidence."""
    return single_image(D, settings.single_confidence, settings.matcher.r_window)
