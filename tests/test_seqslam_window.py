"""``seqslam.window``: the centred sequence of OpenSeqSLAM's code and the trailing one of the paper,
each equal to the authors' definition re-implemented loop by loop on the same matrix
(tests/seqslam_oracle.py: ``matlab/doFindMatches.m`` of OpenSLAM-org/openslam_openseqslam @ 1ff633b,
with ``n_start = N - ds/2`` or, for the paper's ``T - ds … T``, ``n_start = N - ds``), on the dense
path, the tiled path and under the soft-ground-truth mask; the default stays today's matcher."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from seqslam_from_matrix import seqslam_from_matrix
from seqslam_oracle import oracle_contrast_enhance, oracle_seqslam
from test_matcher_axis import route

from vprbench.cli import main
from vprbench.scoring.cell_scoring import evaluate_cell, evaluate_cell_from_descriptors
from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig, seqslam
from vprbench.scoring.seqslam_window import SeqSLAMWindowConfig, in_window, trailing_window
from vprbench.scoring.settings import CellSettings


def diagonal(n_ref, n_q, seed, offset=2, speed=1.0):
    rng = np.random.default_rng(seed)
    D = 1.0 + 0.4 * rng.random((n_ref, n_q))
    for q in range(n_q):
        r = int(offset + q * speed)
        if 0 <= r < n_ref:
            D[r, q] -= 0.7
    return D.astype(np.float32)


def trailing(D, cfg):
    return trailing_window(seqslam(D, cfg), cfg.ds, D.shape[0])


@pytest.mark.parametrize("shape,ds,seed", [((40, 33), 10, 0), ((25, 30), 6, 1), ((30, 12), 5, 2), ((14, 20), 4, 3),
                                           ((30, 7), 6, 4), ((30, 6), 6, 5), ((9, 25), 8, 6)])
def test_both_windows_equal_the_authors_definition_edges_included(shape, ds, seed):
    """Every query, the first and last ds included: unscored where the definition has no sequence,
    the clip at the last reference where the trajectory start + lead runs past it (shape (9, 25))."""
    D = diagonal(*shape, seed, speed=0.9) if seed % 2 else np.random.default_rng(seed).random(shape).astype(np.float32)
    cfg = SeqSLAMConfig(ds=ds, block_size=5)
    for window in ("centred", "trailing"):
        res = in_window(seqslam(D, cfg), window, cfg.ds, shape[0])
        best, conf = oracle_seqslam(D, ds=ds, window=window)
        assert res.best_ref.tolist() == best.tolist(), window
        np.testing.assert_allclose(res.confidence, conf, rtol=1e-4, atol=1e-5, equal_nan=True)
    even = cfg.even_ds
    t = trailing(D, cfg)
    assert (t.best_ref[:even] == -1).all() and np.isnan(t.confidence[:even]).all()
    if shape[1] > even:
        assert (t.best_ref[even:] >= 0).all()  # the last ds/2 queries too, which centred cannot score
    if shape == (9, 25):
        assert (t.best_ref[even:] == shape[0] - 1).any()  # the clip was exercised


def test_the_default_window_is_todays_matcher_and_trailing_moves_it():
    D = diagonal(60, 50, 7)
    cfg = SeqSLAMConfig()
    plain = seqslam(D, cfg)
    cell_default, cell_trailing = {}, {}
    gt = GroundTruth.from_positions(np.arange(60.0) - 2, np.arange(50.0), radius=1.5)
    evaluate_cell(D, gt, CellSettings(cfg), predictions=cell_default)
    evaluate_cell(D, gt, CellSettings(cfg, matcher_configs=(("seqslam", SeqSLAMWindowConfig("trailing")),)),
                  predictions=cell_trailing)
    assert cell_default["seqslam"].best_ref.tobytes() == plain.best_ref.tobytes()
    assert cell_default["seqslam"].confidence.tobytes() == plain.confidence.tobytes()
    got = cell_trailing["seqslam"]
    assert got.best_ref[:10].tolist() == [-1] * 10 and got.best_ref[45:].min() >= 0
    assert got.best_ref[10:].tolist() == [q + 2 for q in range(10, 50)]  # the diagonal, a sequence behind


@pytest.mark.parametrize("chunk", [7, 1024])
@pytest.mark.parametrize("window", ["centred", "trailing"])
def test_the_tiled_path_equals_the_dense_one(window, chunk):
    rng = np.random.default_rng(11)
    ref = rng.normal(size=(80, 12)).astype(np.float32)
    qry = ref[np.clip(np.arange(70) + 3, 0, 79)] + 0.5 * rng.normal(size=(70, 12)).astype(np.float32)
    cfg = SeqSLAMConfig(ds=8)
    D = pairwise_distances(ref, qry, "l1")
    dense = in_window(seqslam(D, cfg), window, cfg.ds, 80)
    tiled = in_window(seqslam_from_matrix(D, cfg, chunk=chunk), window, cfg.ds, 80)
    assert dense.best_ref.tobytes() == tiled.best_ref.tobytes() and dense.confidence.tobytes() == tiled.confidence.tobytes()
    idx = np.arange(80)
    gt = GroundTruth.from_positions(idx.astype(float), np.arange(70.0) + 3, radius=1.5)
    settings = CellSettings(cfg, matcher_configs=(("seqslam", SeqSLAMWindowConfig(window)),))
    dp, tp = {}, {}
    rows, _ = evaluate_cell(D, gt, settings, predictions=dp)
    rows_t, _ = evaluate_cell_from_descriptors(ref, qry, "l1", gt, settings, predictions=tp)
    assert dp["seqslam"].best_ref.tobytes() == dense.best_ref.tobytes() == tp["seqslam"].best_ref.tobytes()
    assert dp["seqslam"].confidence.tobytes() == tp["seqslam"].confidence.tobytes()
    assert str(rows) == str(rows_t)


def masked_oracle(D, soft, cfg, lead):
    """The oracle's search with each query's starts whose match (start + lead, clipped) is one of
    its soft-only references at +inf (the mask rule, tests/test_hostile_parity.py's
    ``masked_oracle_seqslam`` with the sequence's lead), for a sequence ending ``ds - lead`` after it.
    The mask changes only the queries whose unmasked match is soft-only: those are compared."""
    n_ref, n_q = D.shape
    DD = oracle_contrast_enhance(D, cfg.contrast_window)
    ds = cfg.even_ds
    moves = [int(m) for m in cfg.moves()]
    best, conf = np.full(n_q, -1), np.full(n_q, np.nan)
    for n in range(lead, n_q - (ds - lead)):
        score = np.full(n_ref + 1, np.inf)
        for s in range(n_ref + 1):
            if min(s + lead, n_ref - 1) in set(soft[n].tolist()):
                continue
            for m in moves:
                total = sum(DD[s + (k * m) // ds, n - lead + k] if s + (k * m) // ds < n_ref else math.inf
                            for k in range(ds + 1))
                score[s] = min(score[s], total)
        i = int(np.argmin(score))
        lo, hi = i - cfg.r_window // 2, i + cfg.r_window // 2
        m2 = min((score[j] for j in range(n_ref + 1) if j < lo or j > hi), default=math.inf)
        best[n] = min(i + lead, n_ref - 1)
        conf[n] = 1.0 - min(max(score[i] / m2 if m2 > 0 else 1.0, 0.0), 1.0)
    return best, conf


def test_trailing_under_the_soft_mask_is_the_masked_definition_on_both_paths():
    rng = np.random.default_rng(5)
    n = 40
    places = rng.normal(size=(n, 10)).astype(np.float32)
    ref = places + 0.3 * rng.normal(size=(n, 10)).astype(np.float32)
    qry = places[np.clip(np.arange(n) + rng.integers(-3, 4, n), 0, n - 1)] + 0.6 * rng.normal(size=(n, 10)).astype(np.float32)
    idx = np.arange(n)
    gt = GroundTruth.from_matrices(np.abs(idx[:, None] - idx) <= 1, np.abs(idx[:, None] - idx) <= 4)
    cfg = SeqSLAMConfig(ds=6)
    D = pairwise_distances(ref, qry, "l2")
    settings = CellSettings(cfg, soft_ground_truth="mask", matcher_configs=(("seqslam", SeqSLAMWindowConfig("trailing")),))
    dp, tp = {}, {}
    evaluate_cell(D, gt, settings, predictions=dp)
    evaluate_cell_from_descriptors(ref, qry, "l2", gt, settings, predictions=tp)
    plain = trailing(D, cfg)
    was_soft = gt.is_soft(plain.best_ref)
    assert was_soft.any()
    best, conf = masked_oracle(D, gt.soft, cfg, lead=cfg.even_ds)
    for got in (dp["seqslam"], tp["seqslam"]):
        assert got.best_ref.tolist() == best.tolist()
        np.testing.assert_allclose(got.confidence[was_soft], conf[was_soft], rtol=1e-4, atol=1e-5)
        assert got.confidence[~was_soft].tobytes() == plain.confidence[~was_soft].tobytes()  # nobody else moves


def test_the_window_is_a_run_setting_recorded_and_fingerprinted(tmp_path, capsys):
    data = route(tmp_path / "route", n=40)
    base = ["run", "--methods", "seqslam-sad", "--datasets", str(data), "--set", "dataset.tolerance=1",
            "--set", "matcher.ds=4"]
    assert main([*base, "--out", str(tmp_path / "o"), "--run-id", "c"]) == 0
    assert main([*base, "--out", str(tmp_path / "o"), "--run-id", "t", "--set", "seqslam.window=trailing"]) == 0
    c, t = (json.loads((tmp_path / "o" / r / "run.json").read_text()) for r in "ct")
    assert "matcher_config" not in c["config"]
    assert t["config"]["matcher_config"] == {"seqslam": {"window": "trailing"}}
    assert c["config_fingerprint"] != t["config_fingerprint"]
    pc, pt = (pd.read_csv(tmp_path / "o" / r / "predictions" / "route" / "seqslam-sad" / "day__dusk.csv") for r in "ct")
    sc, st = pc[pc.matcher == "seqslam"].best_ref.to_numpy(), pt[pt.matcher == "seqslam"].best_ref.to_numpy()
    assert (st[:4] == -1).all() and (st[4:] >= 0).all() and (sc[:2] == -1).all() and (sc[-2:] == -1).all()
    np.testing.assert_array_equal(st[4:], np.minimum(sc[2:-2] + 2, 39))  # the shift, on a real run
    assert main([*base, "--out", str(tmp_path / "o2"), "--set", "seqslam.window=behind"]) == 2
    err = capsys.readouterr().err
    assert "seqslam.window" in err and "centred" in err and "trailing" in err and "Traceback" not in err
