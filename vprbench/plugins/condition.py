"""How much of the condition a descriptor carries, and removing it: measured on *training* frames only.

* :func:`condition_probe` — accuracy of a fresh linear classifier that predicts the condition
  (season, weather) from descriptors, trained and scored on **disjoint places** (grouped folds over
  contiguous blocks of places, so neighbouring, near-identical frames never sit on both sides), with
  the chance level it must be read against (the share of the most frequent condition).
* :class:`NullspaceProjection` — iterative nullspace projection (INLP; Ravfogel et al., *Null It Out*,
  ACL 2020): train a linear condition classifier, project its weight directions out of the
  descriptors, repeat until a fresh probe on held-out places is within ``tolerance`` of chance.
  Fitted on training descriptors, applied to any descriptors (``(N, D) -> (N, D)``, float32).

A descriptor freed of the condition is the MDFL paper's idea; these let a benchmark test the idea for
every descriptor, not only the one model that claims it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Contiguous places per group of the grouped folds: a place's neighbours (frames a few metres
#: apart, near-identical in one condition) fall in the same fold as the place itself.
PLACE_BLOCK = 10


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


def _classifier(seed: int):
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    return make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000, random_state=seed))


def condition_probe(descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray, *, seed: int = 0,
                    folds: int = 5, max_samples: int = 4000) -> tuple[float, float]:
    """``(accuracy, chance)`` of a linear probe of the condition from ``(N, D)`` descriptors.

    Standardised features, multinomial logistic regression, ``folds`` grouped folds by place block
    (:func:`place_groups`): every score is on places the probe never saw. At most ``max_samples``
    frames (a seeded draw). NaN accuracy with fewer than two conditions or fewer place blocks than
    folds.
    """
    from sklearn.model_selection import GroupKFold

    X = np.asarray(descriptors, dtype=np.float64)
    y, g = np.asarray(conditions), place_groups(places)
    pick = _sample(len(X), max_samples, seed)
    X, y, g = X[pick], y[pick], g[pick]
    chance = chance_level(y)
    if len(np.unique(y)) < 2 or len(np.unique(g)) < folds:
        return float("nan"), chance
    scores = []
    for train, test in GroupKFold(n_splits=folds).split(X, y, g):
        if len(np.unique(y[train])) < 2:
            continue
        scores.append(float((_classifier(seed).fit(X[train], y[train]).predict(X[test]) == y[test]).mean()))
    return (float(np.mean(scores)) if scores else float("nan")), chance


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
        max_iterations: classifiers trained at most (each removes up to ``n_conditions - 1``
            directions, or 1 for two conditions).
        tolerance: stop once a fresh probe on held-out places is within this of chance.
        seed: the classifiers' and the sampling's seed.
        max_samples: training frames used per classifier (a seeded draw).
        basis: ``(k, D)`` orthonormal directions removed (after :meth:`fit`).
        mean: ``(D,)`` training mean (the projection is about it).
        history: per iteration, the held-out probe accuracy before that iteration's removal.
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

        Each iteration trains a classifier on the places of one half of the place blocks, checks a
        fresh one's accuracy on the other half, and projects the classifier's directions out.
        Features are standardised once (the training mean and scale) so directions are comparable.
        """
        X = np.asarray(descriptors, dtype=np.float64)
        y, g = np.asarray(conditions), place_groups(places)
        pick = _sample(len(X), self.max_samples, self.seed)
        X, y, g = X[pick], y[pick], g[pick]
        self.mean = X.mean(axis=0)
        std = X.std(axis=0)
        self.scale = np.where(std > 0, std, 1.0)
        Z = (X - self.mean) / self.scale
        blocks = np.unique(g)
        held = np.isin(g, blocks[1::2])  # every other place block held out: disjoint places
        self.chance = chance_level(y[held])
        basis = np.zeros((0, Z.shape[1]))
        self.history = []
        from sklearn.linear_model import LogisticRegression

        for it in range(self.max_iterations):
            Zp = self._project(Z, basis)
            probe = LogisticRegression(max_iter=2000, random_state=self.seed + it).fit(Zp[~held], y[~held])
            acc = float((probe.predict(Zp[held]) == y[held]).mean())
            self.history.append(acc)
            if acc <= self.chance + self.tolerance:
                break
            new = _orthonormal_rows(np.vstack([basis, self._project(probe.coef_, basis)]))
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

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """``(N, D)`` descriptors with the removed directions projected out, float32, in the
        descriptor's own units (standardise, project, unstandardise)."""
        if self.basis is None:
            raise RuntimeError("NullspaceProjection.transform before fit")
        Z = self._project((np.asarray(descriptors, dtype=np.float64) - self.mean) / self.scale, self.basis)
        return (Z * self.scale + self.mean).astype(np.float32)

    def record(self) -> dict:
        """What ``run.json`` records of the projection: rank removed, iterations, probe history."""
        return {"rank_removed": self.rank_removed, "iterations": len(self.history),
                "probe_history": [round(a, 4) for a in self.history], "chance": round(self.chance, 4)}
