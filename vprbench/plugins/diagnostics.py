"""Training diagnostics every learned method logs — computed on *training* frames only.

Why a learned descriptor wins or loses is rarely visible in its test AUC alone. These helpers
measure, during and after training, what a reviewer asks first:

* a **validation slice** carved from the training range (the last ``share`` of the training
  *places*, held out of training), on which the descriptor's place retrieval is scored every
  epoch beside raw pixels on the same frames (:func:`validation_split`, :func:`retrieval_auc`,
  :func:`pixel_descriptors`) — the only score any default is chosen on;
* how well an image is reconstructed against two trivial predictors, the constant mean grey
  image and each condition's mean image (:func:`reconstruction_baselines`);
* how much of the condition a linear classifier recovers from a code, cross-validated on the
  training frames (:func:`linear_probe`): near 1.0 from ``z_G`` means the "condition-invariant"
  part still carries the condition;
* image grids (:func:`image_grid`) for the swap and reconstruction figures.

Nothing here touches a dataset's test split.
"""
from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np

from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig, seqslam, single_image
from vprbench.plugins.method import TrainSet
from vprbench.scoring.metrics import auc, pr_curve
from vprbench.stages import timed

#: Smallest validation slice (places) on which SeqSLAM with its default ``ds = 10`` scores queries.
MIN_VALIDATION_PLACES = 24


def place_index(train: TrainSet) -> np.ndarray:
    """``(N,)`` place of each training frame: ``train.places`` where the dataset has them, else
    the frame's position within its condition (frames of one condition are in route order)."""
    if train.places is not None:
        return np.asarray(train.places, dtype=np.int64)
    out = np.zeros(len(train), dtype=np.int64)
    for c in range(train.n_conditions):
        sel = np.flatnonzero(train.conditions == c)
        out[sel] = np.arange(len(sel))
    return out


def validation_split(train: TrainSet, share: float) -> tuple[np.ndarray, np.ndarray]:
    """``(fit_indices, validation_indices)`` into ``train``: the validation slice is every frame
    whose place lies in the last ``share`` of the training places (so its places are unseen in
    training, under every condition). Empty validation where ``share`` is 0 or the slice would be
    shorter than :data:`MIN_VALIDATION_PLACES` places."""
    places = place_index(train)
    if share <= 0 or len(train) == 0:
        return np.arange(len(train)), np.zeros(0, dtype=np.int64)
    distinct = np.unique(places)
    n_val = int(round(share * len(distinct)))
    if n_val < MIN_VALIDATION_PLACES or n_val >= len(distinct):
        return np.arange(len(train)), np.zeros(0, dtype=np.int64)
    first_val = distinct[-n_val]
    val = places >= first_val
    return np.flatnonzero(~val), np.flatnonzero(val)


@timed("diagnostics")  # its time is the run's "diagnostics" stage (vprbench.stages)
def retrieval_auc(descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray, metric: str,
                  tolerance: int = 1, matcher: SeqSLAMConfig | None = None) -> dict[str, float]:
    """Mean AUC over condition pairs of place retrieval among ``descriptors`` ``(N, D)``.

    For every pair of conditions (earlier label = reference), frames are put in place order and a
    query matches references within ``tolerance`` places. Returns ``{"seqslam": mean AUC,
    "single": mean AUC}`` (NaN where no pair can be scored).
    """
    matcher = matcher or SeqSLAMConfig()
    conds = sorted(set(int(c) for c in conditions))
    seq, single = [], []
    for a, b in combinations(conds, 2):
        ia, ib = np.flatnonzero(conditions == a), np.flatnonzero(conditions == b)
        ia, ib = ia[np.argsort(places[ia], kind="stable")], ib[np.argsort(places[ib], kind="stable")]
        if min(len(ia), len(ib)) < matcher.min_queries():
            continue
        gt = GroundTruth.from_positions(places[ia].astype(float), places[ib].astype(float), radius=tolerance + 0.5)
        D = pairwise_distances(descriptors[ia], descriptors[ib], metric)
        seq.append(auc(pr_curve(*_best(seqslam(D, matcher)), gt)))
        single.append(auc(pr_curve(*_best(single_image(D, "ratio", matcher.r_window)), gt)))
    return {"seqslam": float(np.mean(seq)) if seq else float("nan"),
            "single": float(np.mean(single)) if single else float("nan")}


def _best(result: Any) -> tuple[np.ndarray, np.ndarray]:
    return result.best_ref, result.confidence


@timed("diagnostics")
def pixel_descriptors(frames: np.ndarray, size: tuple[int, int] = (64, 32), patch: int = 8) -> np.ndarray:
    """Raw-pixel descriptors of uint8 frames ``(N, H, W, C)``: grey, resized to ``size`` (w, h),
    patch-normalised — SeqSLAM's SAD descriptor (compare with ``"l1"``). ``(N, w·h)`` float32."""
    import cv2

    from vprbench.scoring.patch_norm import patch_normalize

    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.shape[-1] == 3 else f[..., 0] for f in frames]
    small = np.stack([cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in grey])
    return patch_normalize(small, patch).reshape(len(frames), -1)


@timed("diagnostics")
def linear_probe(features: np.ndarray, labels: np.ndarray, *, seed: int = 0, folds: int = 5,
                 max_samples: int = 2000) -> float:
    """Cross-validated accuracy of a linear classifier predicting ``labels`` from ``features``.

    Standardised features, multinomial logistic regression, stratified ``folds``-fold CV on at
    most ``max_samples`` frames (a seeded draw). NaN with fewer than two classes or too few
    frames per class.
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    features, labels = np.asarray(features, dtype=np.float64), np.asarray(labels)
    if len(features) > max_samples:
        pick = np.random.default_rng(seed).choice(len(features), max_samples, replace=False)
        features, labels = features[pick], labels[pick]
    counts = np.unique(labels, return_counts=True)[1]
    if len(counts) < 2 or counts.min() < folds:
        return float("nan")
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    return float(cross_val_score(model, features, labels, cv=cv).mean())


@timed("diagnostics")
def reconstruction_baselines(images: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Per-pixel MSE of two trivial predictors on images ``(N, C, H, W)`` in [-1, 1]:
    ``recon_const`` (every pixel the set's mean grey value) and ``recon_cond_mean`` (each
    condition's mean image). A decoder that does not beat them carries no image information."""
    images = np.asarray(images, dtype=np.float64)
    const = float(((images - images.mean()) ** 2).mean())
    cond = np.zeros_like(images)
    for c in np.unique(labels):
        sel = labels == c
        cond[sel] = images[sel].mean(axis=0, keepdims=True)
    return {"recon_const": const, "recon_cond_mean": float(((images - cond) ** 2).mean())}


def image_grid(rows: list[np.ndarray], gap: int = 2) -> np.ndarray:
    """Stack rows of uint8 images ``(k, H, W, 3)`` into one uint8 picture (white gaps)."""
    k = max(len(r) for r in rows)
    h, w = rows[0].shape[1:3]
    grid = np.full((len(rows) * (h + gap) - gap, k * (w + gap) - gap, 3), 255, dtype=np.uint8)
    for i, row in enumerate(rows):
        for j, img in enumerate(row):
            grid[i * (h + gap): i * (h + gap) + h, j * (w + gap): j * (w + gap) + w] = img
    return grid


def to_uint8(images: np.ndarray) -> np.ndarray:
    """``(N, 3, H, W)`` floats in [-1, 1] → ``(N, H, W, 3)`` uint8."""
    x = np.clip((np.asarray(images) + 1.0) * 127.5, 0, 255).round().astype(np.uint8)
    return np.ascontiguousarray(x.transpose(0, 2, 3, 1))


class ValidationSlice:
    """The validation slice of a training set and raw pixels' retrieval score on it.

    Attributes:
        fit_idx: indices into the training set of the frames to train on (the rest).
        frames, labels, places: the validation frames ``(V, H, W, C)``, their condition labels and
            places (empty when the slice is disabled or too short).
        pixels: :func:`retrieval_auc` of :func:`pixel_descriptors` on the slice (``{}`` if empty).
    """

    def __init__(self, train: TrainSet, share: float) -> None:
        self.share = float(share)
        self.fit_idx, val_idx = validation_split(train, share)
        places = place_index(train)
        self.frames = train.frames[val_idx]
        self.labels = np.asarray(train.conditions)[val_idx]
        self.places = places[val_idx]
        self.pixels = retrieval_auc(pixel_descriptors(self.frames), self.labels, self.places, "l1") if len(val_idx) else {}

    def __len__(self) -> int:
        return len(self.frames)

    def score(self, descriptors: np.ndarray, metric: str) -> dict[str, float]:
        """Retrieval AUC of ``descriptors`` of :attr:`frames` (``{}`` if the slice is empty)."""
        return retrieval_auc(descriptors, self.labels, self.places, metric) if len(self) else {}

    def record(self, descriptors: np.ndarray | None, metric: str, *, scores: dict[str, float] | None = None,
               **extra: Any) -> dict[str, Any]:
        """What ``run.json``/``training/*.json`` records: the slice's size and both scores.

        ``scores``: :meth:`score` of the final descriptors where the caller has it already (the
        last epoch's), so the slice is neither described nor scored again; else ``descriptors``
        (``(V, D)`` of :attr:`frames`, or None: no scores) are scored here."""
        out: dict[str, Any] = {"share": self.share, "frames": int(len(self)),
                               "places": int(len(np.unique(self.places))), "fit_frames": int(len(self.fit_idx)), **extra}
        if len(self) and (scores or descriptors is not None):
            mine = scores or self.score(descriptors, metric)
            out.update({"auc_seqslam": mine["seqslam"], "auc_single": mine["single"],
                        "pixels_auc_seqslam": self.pixels["seqslam"], "pixels_auc_single": self.pixels["single"]})
        return out
