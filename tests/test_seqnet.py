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


# ------------------------------------------------------------------------------ in a run
def _run(tmp_path, *extra, n=90, test=40):
    import json

    import pandas as pd
    from test_matcher_axis import route

    from vprbench.cli import main

    data = route(tmp_path / "route", n=n)
    out = tmp_path / "out"
    code = main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(out), "--run-id", "r",
                 "--set", "dataset.tolerance=1", "--set", "matcher.ds=4", "--set", f"dataset.test_frames={test}", *extra])
    if code:
        return code, None, None
    folder = out / "r"
    return code, pd.read_csv(folder / "metrics.csv").set_index("matcher"), json.loads((folder / "run.json").read_text())


def test_seqnet_rows_come_from_a_seqnet_trained_on_the_training_frames_only(tmp_path, monkeypatch):
    """The run's seqnet rows equal fit_seqnet on the unit's training descriptors (frames 0…49 of
    each condition; the test split is the last 40) applied to its test descriptors; the re-ranked
    rows equal rerank_by_sequence of SeqNet's top k on the method's own distances."""
    import vprbench
    from vprbench.methods import seqnet as module

    seen = []
    real = module.fit_seqnet
    monkeypatch.setattr(module, "fit_seqnet", lambda X, *a, **k: seen.append(X.copy()) or real(X, *a, **k))
    params = ["--set", "seqnet.places_per_batch=4", "--set", "seqnet.epochs=2", "--set", "seqnet.dim=8",
              "--set", "seqnet-seqslam.places_per_batch=4", "--set", "seqnet-seqslam.epochs=2",
              "--set", "seqnet-seqslam.dim=8", "--set", "seqnet-seqslam.k=5"]
    code, rows, record = _run(tmp_path, "--matchers", "seqslam,single,seqnet,seqnet-seqslam", *params)
    assert code == 0
    assert rows.index.tolist() == ["seqslam", "single", "seqnet", "seqnet-seqslam"]
    assert (rows.status == "ok").all(), rows.reason.tolist()
    assert record["config"]["matcher_config"]["seqnet-seqslam"]["k"] == 5
    ds = vprbench.get_dataset(str(tmp_path / "route"), tolerance=1, test_frames=40)
    method = vprbench.create_method("seqslam-sad")
    train = {c: method.describe(ds.frames(c, "train", method.input_size, method.color)) for c in ("day", "dusk")}
    test = {c: method.describe(ds.frames(c, "test", method.input_size, method.color)) for c in ("day", "dusk")}
    assert len(seen) == 1 and len(seen[0]) == 100  # one fit for both (same training settings), 50 frames × 2 conditions
    np.testing.assert_array_equal(seen[0], np.concatenate([train["day"], train["dusk"]]))
    gt = ds.ground_truth("day", "dusk")
    from vprbench.engine.config import build_config, matcher_configs
    from vprbench.scoring.distances import pairwise_distances
    from vprbench.scoring.matching import top_k

    configs = dict(matcher_configs(build_config(None, params[1::2], matchers="seqnet,seqnet-seqslam")))
    labels = np.repeat([0, 1], 50)
    places = np.tile(np.arange(50), 2)
    pred = pd_read(tmp_path)
    for name in ("seqnet", "seqnet-seqslam"):
        fitted = real(seen[0], places, labels, configs[name], 0)
        Ds = pairwise_distances(fitted(test["day"]), fitted(test["dusk"]), "cosine")
        if name == "seqnet":
            best = Ds.argmin(axis=0)
        else:
            D = pairwise_distances(test["day"], test["dusk"], method.metric)
            best = module.rerank_by_sequence(D, top_k(Ds, 5), configs[name].window)[1][:, 0]
        assert pred[pred.matcher == name]["best_ref"].tolist() == best.tolist(), name
        r_at_1 = float(np.mean([int(b) in set(gt.matches[q]) for q, b in enumerate(best) if len(gt.matches[q])]))
        assert rows.loc[name, "r_at_1"] == pytest.approx(r_at_1, abs=1e-9)


def pd_read(tmp_path):
    import pandas as pd

    return pd.read_csv(tmp_path / "out" / "r" / "predictions" / "route" / "seqslam-sad" / "day__dusk.csv")


def test_seqnet_without_training_frames_is_na_with_the_reason_and_the_default_run_never_fits(tmp_path, monkeypatch):
    from vprbench.methods import seqnet as module

    monkeypatch.setattr(module, "fit_seqnet", lambda *a, **k: pytest.fail("fitted in a run that does not name seqnet"))
    code, rows, record = _run(tmp_path / "a", n=60, test=60)
    assert code == 0 and rows.index.tolist() == ["seqslam", "single"]
    code, _, _ = _run(tmp_path / "b", "--matchers", "seqslam,seqnet", n=60, test=60)
    import csv

    rows = {r["matcher"]: r for r in csv.DictReader(open(tmp_path / "b" / "out" / "r" / "metrics.csv"))}
    assert code == 0 and rows["seqnet"]["status"] == "n/a" and rows["seqnet"]["auc"] == ""
    assert "matcher 'seqnet' learns on training descriptors: dataset 'route' has no training frames" \
        in rows["seqnet"]["reason"]
    assert rows["seqslam"]["status"] == "ok"


def test_seqnet_on_unordered_frames_is_refused(tmp_path, capsys):
    code, _, _ = _run(tmp_path, "--matchers", "single,seqnet", "--set", "dataset.ordered=false")
    assert code == 2
    assert "matcher 'seqnet' follows the frames' route order, but dataset 'route'" in capsys.readouterr().err


def test_a_cell_without_learned_descriptors_gives_seqnet_an_na_row_with_the_reason():
    import vprbench.methods.seqnet  # noqa: F401 (registers the matchers, as the entry points do)
    from vprbench.scoring.cell_scoring import evaluate_cell
    from vprbench.scoring.ground_truth import GroundTruth
    from vprbench.scoring.settings import CellSettings

    D = np.random.default_rng(0).random((30, 30)).astype(np.float32)
    gt = GroundTruth.from_positions(np.arange(30.0), np.arange(30.0), radius=1.5)
    rows, _ = evaluate_cell(D, gt, CellSettings(matchers=("single", "seqnet")))
    assert rows["seqnet"]["status"] == "n/a" and np.isnan(rows["seqnet"]["auc"])
    assert "matcher 'seqnet' is learned on the training split's descriptors" in rows["seqnet"]["reason"]
    assert rows["single"]["status"] == "ok"


def test_list_shows_the_seqnet_matchers(capsys):
    from vprbench.cli import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "  seqnet             SeqNet sequence descriptors (cosine nearest neighbour)" in out
    assert "  seqnet-seqslam     SeqNet short-list, sequence re-ranking" in out
