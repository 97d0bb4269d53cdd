"""How much of the condition a descriptor carries, and removing it: measured on *training* frames only.

* :func:`condition_probe` — accuracy of a fresh linear classifier that predicts the condition
  (season, weather) from descriptors, trained and scored on **disjoint places** (grouped folds over
  contiguous blocks of places, so neighbouring, near-identical frames never sit on both sides), with
  the chance level it must be read against (the share of the most frequent condition).
* :class:`NullspaceProjection` — iterative nullspace projection (INLP; Ravfogel et al., *Null It Out*,
  ACL 2020), cross-fitted: every third place block is held out; the probe's fold classifiers are
  trained on the other blocks and their weight directions projected out (the first time with the
  fitted frames' condition mean gaps), until the probe *on the held-out blocks* reads no more than
  half of ``tolerance`` above chance (below chance is no condition left to read, see
  :meth:`NullspaceProjection.fit`). Fitted on training descriptors, applied to any
  descriptors (``(N, D) -> (N, D)``, float32). Why the mean gaps, and what the held-out reading
  does and does not promise: docs/condition-invariance.md.

A descriptor freed of the condition is the MDFL paper's idea; these let a benchmark test the idea for
every descriptor, not only the one model that claims it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Contiguous places per group of the grouped folds: a place's neighbours (frames a few metres
#: apart, near-identical in one condition) fall in the same fold as the place itself.
PLACE_BLOCK = 10

#: Every how many place blocks one is held out of INLP's fit (its stopping rule's probe reads them).
HOLD_OUT_EVERY = 3

#: INLP's removed classifiers get ``C = WIDE_C`` (nearly the fold mean gaps, the ``C -> 0`` limit)
#: where the descriptor is more than ``WIDE`` times wider than the frames fitted, ``C = 1`` (the
#: probe's) otherwise: measured on Nordland dev, docs/condition-invariance.md ("A descriptor wider
#: than its frames"): EfficientNet-Lite0 (28 times) reaches chance with 1e-4 and not with 1 or
#: 1e-3; SAD's pixels (2.6 times) do with 1 and not with 1e-4 or 1 / D.
WIDE, WIDE_C = 10, 1e-4

#: Version of :class:`NullspaceProjection`'s fit, part of a ``remove_condition=inlp`` method's
#: descriptor fingerprint: a projection (or projected descriptors) cached by an older fit is never
#: read as this one's. 2: cross-fitted, held-out stopping rule, global mean gaps. 3: patience, one
#: BLAS thread. 4: the span of the fitted frames kept, the removed classifiers' ``C`` by width.
#: 5: a held-out reading below chance stops the fit (it removed up to every direction to climb back).
INLP_VERSION = 5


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


def _logistic(seed: int, C: float = 1.0):
    from sklearn.linear_model import LogisticRegression

    return LogisticRegression(max_iter=2000, random_state=seed, C=C)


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
                  directions: bool = False, C: float = 1.0):
    """See :func:`_grouped_probe`; on one BLAS thread, so the same frames give the same bytes on
    any machine (the classifier's sums depend on the thread count: an INLP fit read 0.3467 on one
    thread and 0.3867 on two, and stopped at different removals)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _grouped_probe(X, y, groups, seed=seed, folds=folds, directions=directions, C=C)


def _grouped_probe(X: np.ndarray, y: np.ndarray, groups: np.ndarray, *, seed: int = 0, folds: int = 5,
                   directions: bool = False, C: float = 1.0) -> tuple[float, float, np.ndarray | None]:
    """The probe of :func:`condition_probe` on every row of ``(N, D)`` ``X`` (fold ``groups`` given):
    ``(accuracy, chance, W)``. ``W``: with ``directions``, ``(k, D)`` weight directions of every
    fold's classifier in ``X``'s own coordinates (``W @ x`` is what the classifiers read; ``k`` is
    ``folds`` × the classifier's rows; a classifier whose weights are all zero gives none), else
    None. ``C``: the classifiers' inverse L2 penalty (1, the probe's, unless INLP asks otherwise)."""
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
        probe = _logistic(seed, C).fit(Ztr, y[train])
        scores.append(float((probe.predict(Zte) == y[test]).mean()))
        if directions:
            coef = probe.coef_ if gram is None else ((probe.coef_ / np.sqrt(w)) @ U.T) @ Z[train].astype(np.float64)
            weights.append((coef / scale)[np.abs(coef).max(axis=1) > 0])  # on standardised features, as on X's own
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
    these projected out every condition has the same mean over these rows, the condition of linear
    guardedness (Belrose et al., LEACE, NeurIPS 2023): in the population they stand for, no linear
    classifier reads the condition better than chance."""
    labels = np.unique(y)
    if len(labels) < 2:
        return np.zeros((0, Z.shape[1]))
    means = np.vstack([Z[y == c].mean(axis=0) for c in labels])
    return means[1:] - means[:1]


def _orthonormal_rows(W: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """An orthonormal basis ``(k, D)`` of the row space of ``W``, leaving out directions whose
    singular value is below ``tol`` (with unit rows given, what is left of a direction already
    projected out is rounding)."""
    if W.size == 0:
        return np.zeros((0, W.shape[1]))
    _, s, vt = np.linalg.svd(W, full_matrices=False)
    return vt[s > tol * max(1.0, float(s.max()))]


def held_out_blocks(groups: np.ndarray, seed: int = 0, every: int = HOLD_OUT_EVERY) -> np.ndarray:
    """``(k,)`` sorted place blocks (of ``groups``, :func:`place_groups`) held out of INLP's fit:
    every ``every``-th block in order along the route, starting at the ``seed % every``-th."""
    blocks = np.unique(np.asarray(groups))
    return blocks[(np.arange(len(blocks)) + int(seed)) % max(1, int(every)) == 0]


@dataclass
class NullspaceProjection:
    """INLP: the condition's linear directions projected out of a descriptor space, cross-fitted.

    Attributes:
        max_iterations: removals at most (each removes the directions of the fit's fold
            classifiers: up to ``folds × (n_conditions - 1)``, or ``folds`` for two conditions).
        tolerance: the held-out probe must read no more than this above chance (``at_chance``).
        stop: the fit stops once the held-out probe reads no more than this above chance, or
            below it (tighter than ``tolerance``: that reading is one noisy draw, and a fresh
            probe must still pass).
        patience: the fit also stops once this many removals in a row have not brought the
            held-out reading nearer chance than the best so far (the best is kept either way: a
            fit that cannot get there stops early instead of running out ``max_iterations``).
        mean_gaps: the first removal also projects out the fitted frames' condition mean gaps
            (:func:`_mean_gaps`, ``C - 1`` directions; a deviation from Ravfogel et al.; False:
            the classifiers' directions only).
        in_span: keep only the span of the fitted (standardised, centred) frames, where it is
            narrower than the descriptor (``D`` > fitted frames: EfficientNet-Lite0's 21,952-D
            map, SAD's 2,048-D pixels on Nordland dev): the fit cannot see the condition outside
            it, so it cannot remove it there (docs/condition-invariance.md, "A descriptor wider
            than its frames"). False: the directions removed only.
        C: the inverse L2 penalty of the classifiers whose directions are removed; None: the
            probe's 1, or :data:`WIDE_C` where the descriptor is more than :data:`WIDE` times wider
            than the frames fitted (with ``C = 1`` on ``D`` ≫ N standardised features the
            classifiers interpolate the fitted frames and their directions barely generalise).
        seed: the classifiers', the sampling's and the held-out blocks' seed.
        max_samples: training frames used (a seeded draw).
        basis: ``(k, D)`` orthonormal directions removed, in standardised units (after :meth:`fit`).
        span: ``(r, D)`` orthonormal basis of the span kept (``in_span``; ``basis`` lies in it), or
            ``(0, D)``: the whole space.
        mean, scale: ``(D,)`` mean and scale of the fitted frames (the projection is about them).
        history: the held-out probe's accuracy before each removal, and after the last one.
        chance: the held-out probe's chance level.
        held_out: the place blocks held out of the fit (:func:`held_out_blocks`).
        frames_fitted, frames_held_out: training frames the directions were fitted on / held out.
        chosen: removals in the projection kept (``history[chosen]`` is its held-out reading).
        reason: why there is no held-out reading (too few place blocks), where there is none.
    """

    max_iterations: int = 50
    tolerance: float = 0.05
    stop: float = 0.025
    patience: int = 10
    mean_gaps: bool = True
    in_span: bool = True
    C: float | None = None
    seed: int = 0
    max_samples: int = 4000
    basis: np.ndarray | None = None
    span: np.ndarray | None = None
    mean: np.ndarray | None = None
    scale: np.ndarray | None = None
    history: list[float] = field(default_factory=list)
    chance: float = float("nan")
    held_out: list[int] = field(default_factory=list)
    frames_fitted: int = 0
    frames_held_out: int = 0
    chosen: int = 0
    reason: str = ""

    def fit(self, descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray) -> "NullspaceProjection":
        """Fit on ``(N, D)`` training descriptors with their conditions and places, cross-fitted.

        The place blocks (:func:`place_groups`) are split: every :data:`HOLD_OUT_EVERY`-th is held
        out (:func:`held_out_blocks`), and the projection never sees their frames — not their
        mean, scale or classifiers. Each iteration runs the probe of :func:`condition_probe` (the
        same definition: grouped folds over place blocks, features standardised over its frames,
        the same classifier) on the **held-out** frames as :meth:`transform` leaves them; it stops
        when that probe reads at most ``stop`` above chance — or below it: with the condition's mean
        gaps removed, what is left of it differs in sign between a fold's training and test blocks,
        which a grouped probe reads as *below* chance (removing more to climb back to chance took
        252 of the 253 directions of MDFL's descriptor on synthetic-weather, AUC 0.401 -> 0.007;
        docs/condition-invariance.md) — else projects out the weight
        directions of the probe's fold classifiers trained on the **fitted** frames (with
        ``mean_gaps``, and the fitted frames' condition mean gaps: after the first removal they are
        zero) and repeats. Where ``patience`` removals in a row bring it no nearer chance, or
        ``max_iterations`` run out first, the basis kept is the one whose held-out
        reading was least above chance, the earliest of equals (:attr:`probe_after` is that reading).
        """
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):  # the same bytes on any machine (see grouped_probe)
            return self._fit(descriptors, conditions, places)

    def _fit(self, descriptors: np.ndarray, conditions: np.ndarray, places: np.ndarray) -> "NullspaceProjection":
        X = np.asarray(descriptors, dtype=np.float64)
        y, g = np.asarray(conditions), place_groups(places)
        pick = _sample(len(X), self.max_samples, self.seed)
        X, y, g = X[pick], y[pick], g[pick]
        held = held_out_blocks(g, self.seed)
        out = np.isin(g, held)
        self.held_out = [int(b) for b in held]
        self.frames_fitted, self.frames_held_out = int((~out).sum()), int(out.sum())
        self.mean = X[~out].mean(axis=0) if (~out).any() else np.zeros(X.shape[1])
        std = X[~out].std(axis=0) if (~out).any() else np.ones(X.shape[1])
        self.scale = np.where(std > 0, std, 1.0)
        Z = (X - self.mean) / self.scale
        del X
        Zf, yf, gf, Zh, yh, gh = Z[~out], y[~out], g[~out], Z[out], y[out], g[out]
        n_blocks = len(np.unique(g))
        self.reason = (f"{len(held)} held-out place blocks (of {n_blocks}, {PLACE_BLOCK} places each): a grouped "
                       "probe needs 5" if len(held) < 5 else f"the held-out frames have {len(np.unique(yh))} condition(s)")
        self.span = _orthonormal_rows(Zf - Zf.mean(axis=0)) if self.in_span and len(Zf) else np.zeros((0, Z.shape[1]))
        if len(self.span) >= Z.shape[1]:
            self.span = np.zeros((0, Z.shape[1]))  # the fitted frames span the whole space: nothing to drop
        Zf, Zh = self._restrict(Zf), self._restrict(Zh)
        C = self.C if self.C is not None else (WIDE_C if Z.shape[1] > WIDE * len(Zf) else 1.0)
        basis = np.zeros((0, Z.shape[1]))
        ranks, self.history = [], []  # basis[:ranks[k]] is the projection read by history[k]
        for _ in range(self.max_iterations + 1):
            acc, self.chance, _ = grouped_probe(self._project(Zh, basis), yh, gh, seed=self.seed)
            self.history.append(acc)
            ranks.append(len(basis))
            if not np.isfinite(acc) or acc - self.chance <= self.stop or len(self.history) > self.max_iterations:
                break
            gaps = np.asarray(self.history) - self.chance
            if len(gaps) > self.patience and gaps[-self.patience:].min() >= gaps[:-self.patience].min():
                break  # no nearer chance in `patience` removals
            Zp = self._project(Zf, basis)
            _, _, W = grouped_probe(Zp, yf, gf, seed=self.seed, directions=True, C=C)
            if self.mean_gaps and not len(basis):
                W = np.vstack([_mean_gaps(Zp, yf), W])
            W = self._restrict(W)  # the classifiers' re-standardisation takes their weights out of the span
            W = W[np.linalg.norm(W, axis=1) > 0]
            W = W / np.linalg.norm(W, axis=1, keepdims=True)  # unit rows: gaps and weights alike
            new = _orthonormal_rows(self._project(W, basis))
            if not len(new):  # nothing new to remove
                break
            basis = np.vstack([basis, new])
        finite = [k for k, a in enumerate(self.history) if np.isfinite(a)]
        self.chosen = min(finite, key=lambda k: (max(self.history[k] - self.chance, 0.0), k)) if finite else 0
        self.basis = basis[: ranks[self.chosen]]
        return self

    def _restrict(self, Z: np.ndarray) -> np.ndarray:
        """Rows of ``Z`` (standardised units) in the span kept (:attr:`span`; all of them where it is empty)."""
        return (Z @ self.span.T) @ self.span if self.span is not None and len(self.span) else Z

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
        """The held-out probe's accuracy after the projection kept (NaN before fit)."""
        return self.history[self.chosen] if self.history else float("nan")

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """``(N, D)`` descriptors with the removed directions projected out, float32, in the
        descriptor's own units (standardise, keep the span, project, unstandardise)."""
        if self.basis is None:
            raise RuntimeError("NullspaceProjection.transform before fit")
        Z = (np.asarray(descriptors, dtype=np.float64) - self.mean) / self.scale
        Z = self._project(self._restrict(Z), self.basis)
        return (Z * self.scale + self.mean).astype(np.float32)

    def record(self) -> dict:
        """What ``run.json`` records of the projection: ``rank_removed``, ``iterations`` (removals
        in the projection kept), ``probe_history`` (the held-out probe before each removal and
        after the last), its ``chance``, ``probe_after`` (the held-out reading of the projection
        kept) with ``at_chance`` (at most ``tolerance`` above chance, or below it), the
        ``held_out_blocks`` (of :data:`PLACE_BLOCK` places), ``frames_fitted`` / ``frames_held_out`` and
        ``span_rank`` (the rank of the span kept, :attr:`span`; 0: the whole space)."""
        def num(a: float) -> float | None:  # JSON has no NaN (too few place blocks for a probe)
            return round(float(a), 4) if np.isfinite(a) else None

        after = self.probe_after
        return {"rank_removed": self.rank_removed, "iterations": int(self.chosen),
                "probe_history": [num(a) for a in self.history], "chance": num(self.chance),
                "probe_after": num(after),
                "at_chance": bool(np.isfinite(after) and after - self.chance <= self.tolerance),
                "held_out_blocks": list(self.held_out), "frames_fitted": self.frames_fitted,
                "frames_held_out": self.frames_held_out,
                "span_rank": 0 if self.span is None else int(len(self.span)),
                **({} if np.isfinite(after) else {"reason": self.reason})}
