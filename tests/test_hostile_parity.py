"""Issue 17, items 16, 17 and 19: parity with the peers on the same matrices and files.

16. Soft ground truth against VPR_Tutorial's own functions, re-implemented below from
    stschubert/VPR_Tutorial ``evaluation/metrics.py``: ``createPR``, ``recallAt100precision`` and
    ``recallAtK`` at commit 4a57070d4d2fb5ffd5d0b7c0fd2ee647c2bd84df (2023-05-11, the version that
    accepted ``GTsoft`` with single-best matching) and at e071309301f7b360449700371a69242ed65cad80
    (HEAD, which refuses that and says to use GTsoft as the hard ground truth); ``demo.py`` takes
    the AUC as ``np.trapz(P, R)``.
17. Ties: one rule (lowest reference index) in the dense, large-cell and k-NN paths.
19. Image names: paths relative to the condition folder (VPR-datasets-downloader's sub-folders
    kept), and hloc's names — relative to whichever image folder hloc was given, as
    cvg/Hierarchical-Localization ``hloc/extract_features.py`` (commit c13273bd) builds them,
    ``Path(p).relative_to(root).as_posix()`` — found by ``precomputed``.
"""
import math

import numpy as np
import pytest

from vprbench.scoring.settings import CellSettings
from vprbench.scoring.cell_scoring import evaluate_cell, evaluate_cell_from_descriptors
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig, seqslam, single_image, top_k


# ------------------------------------------------------------- VPR_Tutorial, re-implemented
def tutorial_create_pr(S_in, GThard, GTsoft=None, n_thresh=100):
    """createPR(S, GThard, GTsoft, matching='single', n_thresh) at 4a57070: soft-only similarities
    are set to min(S) before each query's best match is taken; GTP counts queries with a hard match;
    precision and recall at n_thresh thresholds evenly spaced from the largest best similarity down
    to the smallest, after the start point (R 0, P 1)."""
    GT = np.asarray(GThard, bool)
    S = np.array(S_in, dtype=np.float64, copy=True)
    if GTsoft is not None:
        S[np.asarray(GTsoft, bool) & ~GT] = S.min()
    positives = np.count_nonzero(GT.any(axis=0))
    best = np.argmax(S, axis=0)
    correct = GT[best, np.arange(GT.shape[1])]
    top = S.max(axis=0)
    P, R = [1.0], [0.0]
    for t in np.linspace(top.max(), top.min(), n_thresh):
        accepted = top >= t
        tp, fp = np.count_nonzero(correct & accepted), np.count_nonzero(~correct & accepted)
        P.append(tp / (tp + fp))
        R.append(tp / positives)
    return np.array(P), np.array(R)


def tutorial_recall_at_100_precision(S, GThard, GTsoft=None, n_thresh=100):
    P, R = tutorial_create_pr(S, GThard, GTsoft, n_thresh)
    return R[P == 1].max()


def tutorial_recall_at_k(S_in, GThard, GTsoft=None, K=1):
    """recallAtK at 4a57070 (GTsoft masked to min(S) first; at HEAD the same without GTsoft): over the
    queries with a hard match, the share whose K most similar references hold one."""
    GT = np.asarray(GThard, bool)
    S = np.array(S_in, dtype=np.float64, copy=True)
    if GTsoft is not None:
        S[np.asarray(GTsoft, bool) & ~GT] = S.min()
    keep = GT.sum(axis=0) > 0
    S, GT = S[:, keep], GT[:, keep]
    top = S.argsort(axis=0)[-K:, :]
    return np.sum(GT[top, np.arange(S.shape[1])[None, :]].sum(axis=0) > 0) / S.shape[1]


def soft_case(n=120, hard=1, soft=4, seed=0):
    """``n × n`` similarities of a route whose best matches often land 2–4 frames off (soft-only):
    every value a distinct integer, so the tutorial's evenly spaced thresholds can hit each one."""
    rng = np.random.default_rng(seed)
    r, q = np.arange(n)[:, None], np.arange(n)[None, :]
    offset = rng.integers(-4, 5, n)[None, :]
    score = -np.abs(r - q - offset) + 1.5 * rng.normal(size=(n, n))
    S = np.empty(n * n)
    S[np.argsort(score, axis=None, kind="stable")] = np.arange(n * n)  # ranks: distinct integers
    S = S.reshape(n, n)
    GThard = np.abs(r - q) <= hard
    GTsoft = np.abs(r - q) <= soft
    return S, GThard, GTsoft


def vprbench_single(S, GThard, GTsoft, mode, recall_at=(1, 5)):
    """vprbench's single-image row on D = max(S) + 1 − S (lower = more similar), confidence = −distance."""
    D = (S.max() + 1 - S).astype(np.float32)
    gt = GroundTruth.from_matrices(GThard, GTsoft)
    rows, curves = evaluate_cell(D, gt, CellSettings(SeqSLAMConfig(), "distance", recall_at, soft_ground_truth=mode))
    return rows["single"], curves["single"]


def test_soft_mask_equals_the_tutorials_createPR_that_accepted_gtsoft():
    """The default (mask), through the public ``vprbench.score``, against the tutorial's functions."""
    import vprbench

    S, GThard, GTsoft = soft_case()
    D = (S.max() + 1 - S).astype(np.float32)
    row = vprbench.score(D=D, ground_truth=GroundTruth.from_matrices(GThard, GTsoft), single_confidence="distance",
                         matcher={"ds": 10}).metrics["single"]
    top = np.where(GTsoft & ~GThard, S.min(), S).max(axis=0)
    n_thresh = int(top.max() - top.min()) + 1  # every integer threshold: the exact curve
    P, R = tutorial_create_pr(S, GThard, GTsoft, n_thresh)
    assert row["auc"] == pytest.approx(np.trapezoid(P, R), abs=1e-12)
    assert row["r_at_100p"] == pytest.approx(tutorial_recall_at_100_precision(S, GThard, GTsoft, n_thresh), abs=1e-12)
    assert row["r_at_1"] == pytest.approx(tutorial_recall_at_k(S, GThard, GTsoft, K=1), abs=1e-12)
    assert row["r_at_5"] == pytest.approx(tutorial_recall_at_k(S, GThard, GTsoft, K=5), abs=1e-12)


def test_soft_hard_equals_the_tutorials_current_advice_gtsoft_as_the_hard_ground_truth():
    S, GThard, GTsoft = soft_case()
    row, _ = vprbench_single(S, GThard, GTsoft, "hard")
    top = S.max(axis=0)
    n_thresh = int(top.max() - top.min()) + 1
    P, R = tutorial_create_pr(S, GTsoft, None, n_thresh)  # HEAD: createPR(S, GThard=GTsoft) without GTsoft
    assert row["auc"] == pytest.approx(np.trapezoid(P, R), abs=1e-12)
    assert row["r_at_100p"] == pytest.approx(tutorial_recall_at_100_precision(S, GTsoft, None, n_thresh), abs=1e-12)
    assert row["r_at_1"] == pytest.approx(tutorial_recall_at_k(S, GTsoft, None, K=1), abs=1e-12)


def test_soft_skip_is_the_old_harsher_rule_and_mask_differs_from_it_where_best_matches_are_soft():
    S, GThard, GTsoft = soft_case()
    best = np.argmax(S, axis=0)
    soft_only = (GTsoft & ~GThard)[best, np.arange(S.shape[1])]
    assert soft_only.sum() >= 20  # the case the issue measured: many best matches are soft-only
    mask, _ = vprbench_single(S, GThard, GTsoft, "mask")
    skip, _ = vprbench_single(S, GThard, GTsoft, "skip")
    assert skip["auc"] < mask["auc"] - 0.05


def test_without_soft_references_every_mode_gives_the_same_bytes():
    S, GThard, _ = soft_case()
    D = (S.max() + 1 - S).astype(np.float32)
    gt = GroundTruth.from_matrices(GThard, None)
    out = [evaluate_cell(D, gt, CellSettings(SeqSLAMConfig(ds=6), "ratio", soft_ground_truth=m)) for m in ("mask", "hard", "skip")]
    for rows, curves in out[1:]:
        assert str(rows) == str(out[0][0])  # NaN included
        for m in curves:
            assert curves[m].precision.tobytes() == out[0][1][m].precision.tobytes()


def masked_oracle_seqslam(D, soft, cfg):
    """SeqSLAM loop by loop (the OpenSeqSLAM oracle's arithmetic in float64), with each query's starts
    that would match one of its soft-only references at +inf — the mask rule, independently."""
    from seqslam_oracle import oracle_contrast_enhance

    n_ref, n_q = D.shape
    DD = oracle_contrast_enhance(D, cfg.contrast_window)
    ds = cfg.even_ds
    half = ds // 2
    moves = [int(m) for m in cfg.moves()]
    best, conf = np.full(n_q, -1), np.full(n_q, np.nan)
    for n in range(half, n_q - half):
        score = np.full(n_ref + 1, np.inf)
        for s in range(n_ref + 1):
            if min(s + half, n_ref - 1) in set(soft[n].tolist()):
                continue
            for m in moves:
                rows = [s + (k * m) // ds for k in range(ds + 1)]
                total = sum(DD[r, n - half + k] if r < n_ref else math.inf for k, r in enumerate(rows))
                score[s] = min(score[s], total)
        i = int(np.argmin(score))
        lo, hi = i - cfg.r_window // 2, i + cfg.r_window // 2
        m2 = min((score[j] for j in range(n_ref + 1) if j < lo or j > hi), default=math.inf)
        best[n] = min(i + half, n_ref - 1)
        conf[n] = 1.0 - min(max(score[i] / m2 if m2 > 0 else 1.0, 0.0), 1.0)
    return best, conf


def test_seqslam_under_mask_searches_again_only_the_queries_whose_match_is_soft_only():
    S, GThard, GTsoft = soft_case(n=40, seed=3)
    D = (S.max() + 1 - S).astype(np.float32)
    gt = GroundTruth.from_matrices(GThard, GTsoft)
    cfg = SeqSLAMConfig(ds=6)
    plain = seqslam(D, cfg)
    predictions = {}
    evaluate_cell(D, gt, CellSettings(cfg, "ratio", soft_ground_truth="mask"), predictions=predictions)
    masked = predictions["seqslam"]
    changed = plain.best_ref != masked.best_ref
    was_soft = gt.is_soft(plain.best_ref)
    assert was_soft.any() and (changed <= was_soft).all()  # nobody else moves
    same = ~was_soft
    assert masked.confidence[same].tobytes() == plain.confidence[same].tobytes()
    assert not gt.is_soft(masked.best_ref).any()
    best, conf = masked_oracle_seqslam(D, gt.soft, cfg)
    assert (masked.best_ref[was_soft] == best[was_soft]).all()
    assert masked.confidence[was_soft] == pytest.approx(conf[was_soft], abs=1e-5)


@pytest.mark.parametrize("mode", ["mask", "hard", "skip"])
def test_soft_modes_give_the_same_numbers_in_the_dense_and_the_large_cell_paths(mode):
    rng = np.random.default_rng(5)
    n = 60
    places = rng.normal(size=(n + 8, 16)).astype(np.float32)
    ref = places[:n] + 0.3 * rng.normal(size=(n, 16)).astype(np.float32)
    qry = places[np.clip(np.arange(n) + rng.integers(-3, 4, n), 0, n - 1)] + 0.6 * rng.normal(size=(n, 16)).astype(np.float32)
    idx = np.arange(n)
    gt = GroundTruth.from_matrices(np.abs(idx[:, None] - idx) <= 1, np.abs(idx[:, None] - idx) <= 4)
    from vprbench.scoring.distances import pairwise_distances

    cfg = SeqSLAMConfig(ds=6)
    dense_p, tiled_p = {}, {}
    dense, _ = evaluate_cell(pairwise_distances(ref, qry, "l2"), gt, CellSettings(cfg, "ratio", soft_ground_truth=mode),
                             predictions=dense_p)
    tiled, _ = evaluate_cell_from_descriptors(ref, qry, "l2", gt, CellSettings(cfg, "ratio", soft_ground_truth=mode),
                                              predictions=tiled_p)
    for m in dense_p:
        assert dense_p[m].best_ref.tolist() == tiled_p[m].best_ref.tolist()
        assert dense_p[m].confidence.tobytes() == tiled_p[m].confidence.tobytes()
    assert str(dense) == str(tiled)


# ------------------------------------------------------------------------------ 17. ties
def ternary(rng, n, dim=8, nonzero=4):
    """Rows of ``dim`` values in {-1, 0, 1} with ``nonzero`` non-zeros: every l1, l2 and cosine
    distance between them is exact in float32 (norm 2, products of ±0.5), whatever the summation order."""
    out = np.zeros((n, dim), np.float32)
    for row in out:
        row[rng.choice(dim, nonzero, replace=False)] = rng.choice([-1.0, 1.0], nonzero)
    return out


def tied_descriptors(n=40, seed=0):
    """References where every even reference has an exact twin right after it: each query's
    nearest reference is tied with its twin."""
    rng = np.random.default_rng(seed)
    base = ternary(rng, n // 2)
    return np.repeat(base, 2, axis=0), ternary(rng, n)


@pytest.mark.parametrize("metric", ["l1", "l2", "cosine"])
def test_ties_go_to_the_lowest_reference_index_in_every_path(metric):
    from vprbench.scoring.distances import pairwise_distances
    from vprbench.scoring.knn import nearest, single_image_from_descriptors

    ref, query = tied_descriptors()
    D = pairwise_distances(ref, query, metric)
    assert (np.sort(D, axis=0)[0] == np.sort(D, axis=0)[1]).all()  # every query's best is tied (at least)
    expect = np.array([sorted(range(len(ref)), key=lambda r: (D[r, q], r))[:5] for q in range(D.shape[1])])
    assert (top_k(D, 5) == expect).all()
    assert (single_image(D, "ratio").best_ref == expect[:, 0]).all()
    idx, _ = nearest(ref, query, metric, 5, backend="dense")
    assert (idx == expect).all()
    single, ranked = single_image_from_descriptors(ref, query, metric, "ratio", 10, ranks=5, backend="dense")
    assert (single.best_ref == expect[:, 0]).all() and (ranked == expect).all()
    # the dense and the large-cell cell: the same best references, confidences and numbers
    gt = GroundTruth.aligned(len(ref), len(query), 1)
    dense_p, tiled_p = {}, {}
    dense, _ = evaluate_cell(D, gt, CellSettings(SeqSLAMConfig(ds=4), "ratio"), predictions=dense_p)
    tiled, _ = evaluate_cell_from_descriptors(ref, query, metric, gt, CellSettings(SeqSLAMConfig(ds=4), "ratio"), predictions=tiled_p)
    assert dense_p["single"].best_ref.tolist() == tiled_p["single"].best_ref.tolist() == expect[:, 0].tolist()
    assert dense_p["single"].confidence.tobytes() == tiled_p["single"].confidence.tobytes()
    assert str(dense) == str(tiled)


def test_faiss_orders_exact_ties_by_lowest_index_too():
    from vprbench.scoring.knn import faiss_available, nearest

    if not faiss_available():
        pytest.skip("faiss is not installed")
    ref, query = tied_descriptors()
    for metric in ("l2", "cosine"):
        idx, dist = nearest(ref, query, metric, 4, backend="faiss")
        tied = dist[:, 0] == dist[:, 1]
        assert (idx[tied, 0] < idx[tied, 1]).all()


# ----------------------------------------------------------------------------- 19. names
def test_image_names_keep_sub_folders_and_precomputed_finds_hloc_names(tmp_path):
    """VPR-datasets-downloader layout with a query in two sub-folders under one file name."""
    import h5py
    from layout_fixtures import utm_layout

    from vprbench.plugins.dataset_registry import get_dataset
    from vprbench.plugins.method_registry import create_method

    root = utm_layout(tmp_path / "pitts", n_db=20)
    db = root / "images" / "test" / "database"
    files = sorted(db.glob("*.png"))
    for i, f in enumerate(files[:10]):  # half the database moves into a/ and b/, one name in both
        (db / ("a" if i % 2 else "b")).mkdir(exist_ok=True)
        f.rename(db / ("a" if i % 2 else "b") / f.name)
    twin = next((db / "a").glob("*.png"))
    (db / "b" / twin.name).write_bytes(twin.read_bytes())
    ds = get_dataset(str(root))
    names = ds.image_names("database", "test")
    assert len(names) == len(set(names)) == 21
    assert f"database/a/{twin.name}" in names and f"database/b/{twin.name}" in names
    # hloc, given the dataset root as its image folder, names images images/test/database/a/…
    rng = np.random.default_rng(0)
    all_names = [n for c in ds.conditions for n in ds.image_names(c, "test")]
    vectors = rng.normal(size=(len(all_names), 6)).astype(np.float32)
    with h5py.File(tmp_path / "global-feats.h5", "w") as f:
        for name, v in zip(all_names, vectors):
            f.create_group(f"images/test/{name}").create_dataset("global_descriptor", data=v)
    method = create_method("precomputed", {"file": str(tmp_path / "global-feats.h5"), "metric": "l2"})
    got = method.describe_images(names)
    assert np.array_equal(got, vectors[[all_names.index(n) for n in names]])
