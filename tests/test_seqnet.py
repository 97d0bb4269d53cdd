"""SeqNet (methods/seqnet.py) against the authors' code re-implemented in tests/seqnet_authors.py
(oravus/seqNet @ 6b83d36): the model's forward with the same seeded weights, the sequence windows,
the hierarchical re-ranking score; and its training on training descriptors: seeded, the place term,
the epoch chosen on the validation slice, a better retrieval than the raw descriptors."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from seqnet_authors import aggregateMatchScores, authors_pool, getSeqInds

from vprbench.errors import ConfigError, MethodError
from vprbench.methods.seqnet import (SeqNet, SeqNetConfig, SeqNetSeqSLAMConfig, describe_sequences, fit_seqnet,
                                     rerank_by_sequence, sequence_windows)
from vprbench.params import build


@pytest.mark.parametrize("in_dim,dim,L,w", [(16, 8, 5, 3), (32, 32, 10, 5), (7, 12, 3, 3), (9, 4, 1, 1)])
def test_forward_equals_the_authors_with_the_same_weights(in_dim, dim, L, w):
    torch.manual_seed(in_dim * 100 + L)
    ours = SeqNet(in_dim, dim, w)
    theirs = authors_pool(in_dim, dim, L, w)
    theirs[0].load_state_dict(ours.state_dict())  # the same seeded weights, their module names
    x = torch.randn(6, L, in_dim)
    with torch.no_grad():
        np.testing.assert_allclose(ours(x).numpy(), theirs(x).numpy(), rtol=1e-5, atol=1e-6)
        assert torch.allclose(ours(x).norm(dim=1), torch.ones(6))
        if L == 1:
            np.testing.assert_allclose(ours(x[:, 0]).numpy(), theirs(x[:, 0]).numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("n,L", [(20, 5), (20, 4), (7, 7), (12, 1), (30, 10)])
def test_sequence_windows_are_the_authors_getSeqInds(n, L):
    assert sequence_windows(n, L).tolist() == [getSeqInds(i, L, n).tolist() for i in range(n)]


def test_describe_is_the_model_on_each_frames_window():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(25, 6)).astype(np.float32)
    torch.manual_seed(1)
    model = SeqNet(6, 4, 3)
    out = describe_sequences(model, X, 5, batch=7)
    with torch.no_grad():
        want = torch.stack([model(torch.from_numpy(X[getSeqInds(i, 5, 25)])[None])[0] for i in range(25)]).numpy()
    np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-6)


def test_rerank_score_is_the_authors_aggregateMatchScores():
    rng = np.random.default_rng(2)
    ref, qry = rng.normal(size=(30, 5)), rng.normal(size=(22, 5))
    L = 5
    D = np.linalg.norm(ref[:, None] - qry[None], axis=2)  # the authors' torch.cdist: L2
    shortlist = np.stack([rng.permutation(30)[:6] for _ in range(22)])
    scores, order = rerank_by_sequence(D, shortlist, L)
    db = torch.from_numpy(ref[sequence_windows(30, L)])
    q = torch.from_numpy(qry[sequence_windows(22, L)])
    theirs = aggregateMatchScores(db, q, shortlist)  # (K, numQ)
    np.testing.assert_allclose(scores, theirs.T, rtol=1e-5, atol=1e-6)
    best = shortlist[np.arange(22), np.argsort(theirs, axis=0)[0]]
    assert order[:, 0].tolist() == best.tolist()


def traversals(n_places=240, n_cond=3, dim=12, seed=0):
    """Conditions of one route: each place a smooth random walk plus a per-condition shift and noise."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(size=(n_places, dim)), axis=0) * 0.3
    X, places, conds = [], [], []
    for c in range(n_cond):
        X.append(walk + rng.normal(size=dim) + 1.2 * rng.normal(size=(n_places, dim)))
        places.append(np.arange(n_places))
        conds.append(np.full(n_places, c))
    return np.concatenate(X).astype(np.float32), np.concatenate(places), np.concatenate(conds)


def test_training_is_seeded_chooses_on_validation_and_beats_the_raw_descriptors():
    X, places, conds = traversals()
    cfg = SeqNetConfig(dim=16, epochs=4, places_per_batch=8)
    a, b = fit_seqnet(X, places, conds, cfg, seed=3), fit_seqnet(X, places, conds, cfg, seed=3)
    for k, t in a.model.state_dict().items():
        assert torch.equal(t, b.model.state_dict()[k]), k
    c = fit_seqnet(X, places, conds, cfg, seed=4)
    assert not torch.equal(a.model.conv.weight, c.model.conv.weight)
    assert len(a.history) == 4 and all("val_auc" in h and np.isfinite(h["loss"]) for h in a.history)
    assert a.epoch == int(np.argmax([h["val_auc"] for h in a.history]))
    # test traversals never seen: sequences of the same route, new noise
    T, tp, tc = traversals(seed=9)
    ref, qry = T[tc == 0], T[tc == 1]
    from vprbench.scoring.distances import pairwise_distances

    def r_at_1(r, q, metric):
        best = pairwise_distances(r, q, metric).argmin(axis=0)
        return float(np.mean(np.abs(best - np.arange(len(q))) <= 1))
    assert r_at_1(a(ref), a(qry), "cosine") > r_at_1(ref, qry, "cosine")


def test_a_training_set_of_one_condition_is_refused_in_one_line():
    X, places, conds = traversals(n_cond=1)
    with pytest.raises(MethodError, match="at least two conditions"):
        fit_seqnet(X, places, conds, SeqNetConfig(epochs=1), seed=0)


def test_parameters_are_range_checked_with_their_names():
    with pytest.raises(ConfigError, match="seqnet.kernel=7 is wider than seqnet.window=5"):
        build(SeqNetConfig, {"kernel": 7}, "seqnet")
    with pytest.raises(ConfigError, match="window"):
        build(SeqNetConfig, {"window": 0}, "seqnet")
    with pytest.raises(ConfigError, match="k"):
        build(SeqNetSeqSLAMConfig, {"k": 0}, "seqnet-seqslam")
    assert (SeqNetConfig().window, SeqNetConfig().kernel, SeqNetSeqSLAMConfig().k) == (5, 3, 20)
