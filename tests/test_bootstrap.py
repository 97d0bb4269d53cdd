"""The bootstrap over queries: weighted AUC equals the AUC of the explicitly resampled cell."""
from __future__ import annotations

import numpy as np
import pytest

from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.metrics import BOOTSTRAP_BLOCK, QueryOutcome, auc, bootstrap_auc, pr_curve


def _cell(rng, nq=40, nr=40):
    gt = GroundTruth.explicit([np.flatnonzero(rng.random(nr) < 0.05) for _ in range(nq)], nr)
    best = rng.integers(-1, nr, nq)
    conf = rng.integers(0, 6, nq).astype(float)  # many ties
    conf[rng.random(nq) < 0.1] = np.nan
    return gt, best, conf


@pytest.mark.parametrize("trial", range(20))
def test_weighted_auc_equals_the_auc_of_the_resampled_queries(trial):
    rng = np.random.default_rng(trial)
    gt, best, conf = _cell(rng)
    outcome = QueryOutcome.of(best, conf, gt)
    assert bootstrap_auc(outcome, np.ones((1, gt.n_query)))[0] == pytest.approx(auc(pr_curve(best, conf, gt)), abs=1e-12)
    idx = rng.integers(0, gt.n_query, gt.n_query)
    resampled = GroundTruth.explicit([gt.matches[i] for i in idx], gt.n_ref)
    expected = auc(pr_curve(best[idx], conf[idx], resampled)) if resampled.has_match.any() else np.nan
    got = bootstrap_auc(outcome, np.bincount(idx, minlength=gt.n_query)[None, :])[0]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_hand_computed_weights():
    # queries: 0 correct conf 3, 1 wrong conf 2, 2 correct conf 1; all have a match.
    o = QueryOutcome(np.array([0, 1, 2]), np.array([3.0, 2.0, 1.0]), np.array([True, False, True]),
                     np.array([True, True, True]))
    # weights (2, 0, 1): Q+ = 3; points (1/3·2=2/3, 1) then (1, 3/3... ) — query 1 not drawn
    # threshold 3: tp=2, fp=0 → (r=2/3, p=1); threshold 2: unchanged; threshold 1: tp=3 → (1, 1)
    assert bootstrap_auc(o, np.array([[2, 0, 1]]))[0] == pytest.approx(1.0)
    # all ones: (1/3, 1), (1/3, 1/2), (2/3, 2/3) → 1/3·1 + 0 + 1/3·(1/2+2/3)/2
    assert bootstrap_auc(o, np.ones((1, 3)))[0] == pytest.approx(1 / 3 + (1 / 2 + 2 / 3) / 6)
    # a resample without any query that has a match: undefined
    o2 = QueryOutcome(o.best_ref, o.confidence, o.correct, np.array([True, False, False]))
    assert np.isnan(bootstrap_auc(o2, np.array([[0, 2, 1]]))[0])


def _reference_bootstrap_auc(outcome: QueryOutcome, weights: np.ndarray) -> np.ndarray:
    """bootstrap_auc as first written (every intermediate array built anew): the in-place version
    must give these bytes, so a report's intervals do not move when it got faster."""
    w = np.asarray(weights, dtype=np.float64)
    n_pos = w @ outcome.has_match.astype(np.float64)
    conf = outcome.confidence
    scored = np.flatnonzero((outcome.best_ref >= 0) & ~np.isnan(conf))
    out = np.full(len(w), np.nan)
    if len(scored) == 0:
        out[n_pos > 0] = 0.0
        return out
    order = scored[np.argsort(-conf[scored], kind="stable")]
    c = conf[order]
    last = np.r_[np.flatnonzero(c[1:] != c[:-1]), len(c) - 1]
    ww = w[:, order]
    tp = np.cumsum(ww * outcome.correct[order], axis=1)[:, last]
    fp = np.cumsum(ww * ~outcome.correct[order], axis=1)[:, last]
    accepted = tp + fp
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(accepted > 0, tp / np.where(accepted > 0, accepted, 1), 1.0)
        recall = tp / np.where(n_pos > 0, n_pos, 1)[:, None]
    r = np.hstack([np.zeros((len(w), 1)), recall])
    p = np.hstack([np.ones((len(w), 1)), precision])
    area = np.sum(np.diff(r, axis=1) * (p[:, 1:] + p[:, :-1]) / 2.0, axis=1)
    out[n_pos > 0] = area[n_pos > 0]
    return out


@pytest.mark.parametrize("trial", range(60))
def test_bootstrap_auc_bytes_equal_the_direct_computation(trial):
    rng = np.random.default_rng([7, trial])
    # every other trial more resamples than one block of bootstrap_auc holds: the blocks must join seamlessly
    q, b = int(rng.integers(1, 120)), int(rng.integers(1, 40) if trial % 2 else rng.integers(BOOTSTRAP_BLOCK + 1, 3 * BOOTSTRAP_BLOCK))
    conf = np.round(rng.random(q), int(rng.integers(1, 4)))  # rounded: ties between queries
    conf[rng.random(q) < 0.15] = np.nan
    outcome = QueryOutcome(rng.integers(-1, 9, q), conf, rng.random(q) < rng.random(), rng.random(q) < rng.random())
    kind = trial % 3
    weights = (rng.multinomial(q, np.full(q, 1 / q), size=b) if kind == 0 else
               rng.random((b, q)) * 3 if kind == 1 else np.zeros((b, q)))
    expected, got = _reference_bootstrap_auc(outcome, weights), bootstrap_auc(outcome, weights)
    assert got.tobytes() == expected.tobytes()
