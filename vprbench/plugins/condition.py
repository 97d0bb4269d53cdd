"""How much of the condition a descriptor carries, and removing it: measured on *training* frames only.

* :func:`condition_probe` — accuracy of a fresh linear classifier that predicts the condition
  (season, weather) from descriptors, trained and scored on **disjoint places** (grouped folds over
  contiguous blocks of places, so neighbouring, near-identical frames never sit on both sides), with
  the chance level it must be read against (the share of the most frequent condition).
* :class:`NullspaceProjection` — iterative nullspace projection (INLP; Ravfogel et al., *Null It Out*,
  ACL 2020): run the probe above, project its classifiers' weight directions out of the
  descriptors together with each place block's condition mean gaps, repeat until the probe itself
  is within half of ``tolerance`` of chance. Fitted on training descriptors, applied to any
  descriptors (``(N, D) -> (N, D)``, float32). The classifiers' directions alone are not enough on
  wide descriptors: on EfficientNet-Lite0's 21,952-D map the season stays readable through the
  many directions each fold's classifier did not need (docs/condition-invariance.md).

A descriptor freed of the condition is the MDFL paper's idea; these let a benchmark test the idea for
every descriptor, not only the one model that claims it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Contiguous places per group of the grouped folds: a place's neighbours (frames a few metres
#: apart, near-identical in one condition) fall in the same fold as the place itself.
PLACE_BLOCK = 10

#: Share of the place blocks' condition mean gaps (their squared norm) that each INLP removal
#: takes out with the classifiers' directions.
GAP_ENERGY = 0.9


def place_groups(places: np.ndarray, block: int = PLACE_BLOCK) -> np.ndarray:
    """``(N,)`` fold group of each frame: its place index divided into blocks of ``block`` places."""
    places = np.asarray(places, dtype=np.int64)
    return (places - places.min()) // max(1, int(block)) if len(places) else places


def chance_level(labels: np.ndarray) -> float:
    """Accuracy of always predicting the most frequent label (what a probe must beat)."""
    labels = np.asarray(labels)
    if len(labels) == 0:
        return float("nan")
    return float(np.unique(labels, return_counts=True)[1].max() / len(labels))


def _sample(n: int, max_samples: int, seed: int) -> np.ndarray:
    if n <= max_samples:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_samples, replace=False))


def _logistic(seed: int):
    from sklearn.linear_model import LogisticRegression

    return LogisticRegression(max_iter=2000, random_state=seed)


def condition_probe(descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray, *, seed: int = 0,
                    folds: int = 5, max_samples: int = 4000) -> tuple[float, float]:
    """``(accuracy, chance)`` of a linear probe of the condition from ``(N, D)`` descriptors.

    Features standardised over the probe's frames (their mean and scale: no label is used),
    multinomial logistic regression, ``folds`` grouped folds by place block (:func:`place_groups`):
    every score is on places the probe never saw. At most ``max_samples`` frames (a seeded draw).
    NaN accuracy with fewer than two conditions or fewer place blocks than folds.

    Descriptors wider than their frames (EfficientNet-Lite0's 21,952-D map on a few hundred
    frames) are probed in coordinates of each fold's training rows' span, from one ``(N, N)``
    Gram matrix: an L2-regularised linear classifier's weights lie in the span of its training
    rows (the representer theorem), and orthonormal coordinates keep every inner product and
    norm, so it is the same classifier, at a fraction of the cost.
    """
    X = np.asarray(descriptors)
    pick = _sample(len(X), max_samples, seed)
    accuracy, chance, _ = grouped_probe(X[pick], np.asarray(conditions)[pick], place_groups(places)[pick],
                                        seed=seed, folds=folds)
    return accuracy, chance


def grouped_probe(X: np.ndarray, y: np.ndarray, groups: np.ndarray, *, seed: int = 0, folds: int = 5,
                  directions: bool = False) -> tuple[float, float, np.ndarray | None]:
    """The probe of :func:`condition_probe` on every row of ``(N, D)`` ``X`` (fold ``groups`` given):
    ``(accuracy, chance, W)``. ``W``: with ``directions``, ``(k, D)`` weight directions of every
    fold's classifier in ``X``'s own coordinates (``W @ x`` is what the classifiers read; ``k`` is
    ``folds`` × the classifier's rows), else None."""
    from sklearn.model_selection import GroupKFold

    chance = chance_level(y)
    if len(np.unique(y)) < 2 or len(np.unique(groups)) < folds:
        return float("nan"), chance, (np.zeros((0, X.shape[1])) if directions else None)
    wide = X.shape[1] > X.shape[0]
    # wide: standardised and multiplied in float32 (a third of the time; a probe's precision to spare)
    Z, scale = _standardise(X, np.float32 if wide else np.float64)
    gram = (Z @ Z.T).astype(np.float64) if wide else None
    scores, weights = [], []
    for train, test in GroupKFold(n_splits=folds).split(X, y, groups):
        if len(np.unique(y[train])) < 2:
            continue
        if gram is None:
            Ztr, Zte = Z[train], Z[test]
        else:
            w, U = _gram_basis(gram[np.ix_(train, train)])
            Ztr, Zte = U * np.sqrt(w), gram[np.ix_(test, train)] @ U / np.sqrt(w)
        probe = _logistic(seed).fit(Ztr, y[train])
        scores.append(float((probe.predict(Zte) == y[test]).mean()))
        if directions:
            coef = probe.coef_ if gram is None else ((probe.coef_ / np.sqrt(w)) @ U.T) @ Z[train].astype(np.float64)
            weights.append(coef / scale)  # a weight on standardised features, as one on X's own
    W = (np.vstack(weights) if weights else np.zeros((0, X.shape[1]))) if directions else None
    return (float(np.mean(scores)) if scores else float("nan")), chance, W


def _standardise(X: np.ndarray, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """``(N, D)`` rows less their mean, over their scale (1 where a feature is constant), as ``dtype``
    (the mean and scale summed in float64), and that ``(D,)`` scale."""
    X = np.asarray(X, dtype=dtype)
    mean = X.mean(axis=0, dtype=np.float64)
    std = X.std(axis=0, dtype=np.float64)
    scale = np.where(std > 0, std, 1.0)
    return ((X - mean.astype(dtype)) / scale.astype(dtype)).astype(dtype, copy=False), scale


def _gram_basis(gram: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues ``(r,)`` and eigenvectors ``(n, r)`` of a Gram matrix ``Z Z^T``, the null ones left
    out: ``(U^T Z) / sqrt(w)`` is an orthonormal basis of the rows' span."""
    w, U = np.linalg.eigh(gram)
    keep = w > tol * max(1.0, float(w.max(initial=0.0)))
    return w[keep], U[:, keep]


def _mean_gaps(Z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(C - 1, D)``: each condition's mean row of ``(N, D)`` ``Z`` less the first condition's. With
    these projected out every condition has the same mean, and no linear classifier reads the
    condition better than chance in expectation (Belrose et al., LEACE, NeurIPS 2023)."""
    labels = np.unique(y)
    if len(labels) < 2:
        return np.zeros((0, Z.shape[1]))
    means = np.vstack([Z[y == c].mean(axis=0) for c in labels])
    return means[1:] - means[:1]


def _principal_rows(G: np.ndarray, energy: float = GAP_ENERGY) -> np.ndarray:
    """``(k, D)``: the fewest leading right singular vectors of ``(m, D)`` ``G`` that carry
    ``energy`` of its squared norm (the directions of most of the place blocks' mean gaps; not all
    of them, so a descriptor narrower than its blocks is not emptied in one step)."""
    if G.size == 0 or not np.any(G):
        return np.zeros((0, G.shape[1]))
    _, s, vt = np.linalg.svd(G, full_matrices=False)
    share = np.cumsum(s ** 2) / np.sum(s ** 2)
    return vt[: int(np.searchsorted(share, energy)) + 1]


def _orthonormal_rows(W: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """An orthonormal basis ``(k, D)`` of the row space of ``W``."""
    if W.size == 0:
        return np.zeros((0, W.shape[1]))
    _, s, vt = np.linalg.svd(W, full_matrices=False)
    return vt[s > tol * max(1.0, float(s.max()))]


@dataclass
class NullspaceProjection:
    """INLP: the condition's linear directions projected out of a descriptor space.

    Attributes:
        max_iterations: removals at most (each removes the directions of the probe's fold
            classifiers: up to ``folds × (n_conditions - 1)``, or ``folds`` for two conditions).
        tolerance: a fresh probe must read within this of chance; the fit stops at half of it.
        seed: the classifiers' and the sampling's seed.
        max_samples: training frames used (a seeded draw).
        basis: ``(k, D)`` orthonormal directions removed, in standardised units (after :meth:`fit`).
        mean, scale: ``(D,)`` training mean and scale (the projection is about them).
        history: the grouped probe's accuracy before each removal, and after the last one
            (its last entry is :attr:`probe_after`).
        chance: the probe's chance level on the fitted frames.
    """

    max_iterations: int = 50
    tolerance: float = 0.05
    seed: int = 0
    max_samples: int = 4000
    basis: np.ndarray | None = None
    mean: np.ndarray | None = None
    scale: np.ndarray | None = None
    history: list[float] = field(default_factory=list)
    chance: float = float("nan")

    def fit(self, descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray) -> "NullspaceProjection":
        """Fit on ``(N, D)`` training descriptors with their conditions and places.

        Each iteration runs the probe of :func:`condition_probe` (the same definition: grouped
        folds over place blocks, features standardised over the frames, the same classifier) on
        the descriptors as :meth:`transform` would leave them; it stops when that probe is within
        half of ``tolerance`` of chance (a margin for the probe's own sampling noise), else
        projects out the weight directions of every fold's classifier and the leading directions
        of the place blocks' condition mean gaps (:func:`_principal_rows` of :func:`_mean_gaps`:
        :data:`GAP_ENERGY` of them; with the gaps gone, no fold of a grouped split over these blocks
        sees a mean difference to learn), and
        repeats. So the stopping check *is* the fresh probe, on the fitted frames;
        :attr:`probe_after` is its last reading. Features are standardised once (the training
        mean and scale) and the directions kept in those units.
        """
        X = np.asarray(descriptors, dtype=np.float64)
        y, g = np.asarray(conditions), place_groups(places)
        pick = _sample(len(X), self.max_samples, self.seed)
        X, y, g = X[pick], y[pick], g[pick]
        self.mean = X.mean(axis=0)
        std = X.std(axis=0)
        self.scale = np.where(std > 0, std, 1.0)
        Z = (X - self.mean) / self.scale
        del X
        basis = np.zeros((0, Z.shape[1]))
        self.history = []
        for _ in range(self.max_iterations + 1):
            # the probe standardises again: the same classifier reads Zp as it would read transform(X)
            acc, self.chance, W = grouped_probe(self._project(Z, basis), y, g, seed=self.seed, directions=True)
            self.history.append(acc)
            # half the tolerance: a fresh probe elsewhere (other frames, other fold boundaries) reads
            # a few points either side of this one, and must still be within the tolerance
            if not np.isfinite(acc) or acc <= self.chance + self.tolerance / 2 or len(self.history) > self.max_iterations:
                break
            Zp = self._project(Z, basis)
            gaps = _principal_rows(np.vstack([_mean_gaps(Zp[g == b], y[g == b]) for b in np.unique(g)]))
            new = _orthonormal_rows(np.vstack([basis, self._project(np.vstack([gaps, W]), basis)]))
            if len(new) == len(basis):  # nothing new to remove
                break
            basis = new
        self.basis = basis
        return self

    @staticmethod
    def _project(Z: np.ndarray, basis: np.ndarray) -> np.ndarray:
        """Rows of ``Z`` with the span of ``basis`` removed (no ``D × D`` projector is formed:
        4096-D and wider descriptors stay in memory)."""
        return Z - (Z @ basis.T) @ basis if len(basis) else Z

    @property
    def rank_removed(self) -> int:
        return 0 if self.basis is None else int(len(self.basis))

    @property
    def probe_after(self) -> float:
        """The grouped probe's accuracy on the fitted frames after the projection (NaN before fit)."""
        return self.history[-1] if self.history else float("nan")

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """``(N, D)`` descriptors with the removed directions projected out, float32, in the
        descriptor's own units (standardise, project, unstandardise)."""
        if self.basis is None:
            raise RuntimeError("NullspaceProjection.transform before fit")
        Z = self._project((np.asarray(descriptors, dtype=np.float64) - self.mean) / self.scale, self.basis)
        return (Z * self.scale + self.mean).astype(np.float32)

    def record(self) -> dict:
        """What ``run.json`` records of the projection: rank removed, removals made, the probe's
        history, its chance level, and ``probe_after`` (the grouped probe after the projection)
        with ``at_chance`` (within ``tolerance`` of chance: False where ``max_iterations`` ran out)."""
        after = self.probe_after
        return {"rank_removed": self.rank_removed, "iterations": len(self.history),
                "probe_history": [round(a, 4) for a in self.history], "chance": round(self.chance, 4),
                "probe_after": round(after, 4),
                "at_chance": bool(np.isfinite(after) and after <= self.chance + self.tolerance)}
