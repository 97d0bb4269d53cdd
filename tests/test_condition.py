"""Condition leakage and its removal (vprbench.plugins.condition): the probe reads a linearly encoded
condition and only that; INLP leaves a fresh probe on held-out places within 0.05 of chance, on a
matrix built to carry the condition and on real Nordland descriptors."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from vprbench.plugins.condition import NullspaceProjection, chance_level, condition_probe, place_groups


def route(n_places=240, n_cond=4, dim=128, cond_scale=0.8, seed=0):
    """Descriptors = place code + condition code + noise, each place seen once per condition."""
    rng = np.random.default_rng(seed)
    places = np.tile(np.arange(n_places), n_cond)
    conds = np.repeat(np.arange(n_cond), n_places)
    X = (rng.normal(size=(n_places, dim))[places] + cond_scale * rng.normal(size=(n_cond, dim))[conds]
         + 0.3 * rng.normal(size=(len(places), dim)))
    return X.astype(np.float32), conds, places


def test_place_groups_keep_neighbours_together():
    g = place_groups(np.array([5, 6, 14, 15, 25]), block=10)
    assert g.tolist() == [0, 0, 0, 1, 2]


def test_chance_is_the_most_frequent_condition():
    assert chance_level(np.array([0, 0, 0, 1])) == 0.75
    assert np.isnan(chance_level(np.array([])))


def test_probe_reads_an_encoded_condition_and_not_a_missing_one():
    X, conds, places = route()
    acc, chance = condition_probe(X, conds, places)
    assert chance == 0.25 and acc > 0.95
    X0, _, _ = route(cond_scale=0.0)
    acc0, _ = condition_probe(X0, conds, places)
    assert abs(acc0 - 0.25) < 0.08


def test_inlp_brings_a_fresh_probe_to_chance_and_keeps_the_places():
    X, conds, places = route(seed=1)
    proj = NullspaceProjection(seed=0).fit(X, conds, places)
    assert proj.rank_removed >= 3 and proj.history[0] > 0.9
    Xp = proj.transform(X)
    assert Xp.shape == X.shape and Xp.dtype == np.float32
    acc, chance = condition_probe(Xp, conds, places, seed=7)  # a fresh probe, another seed
    assert acc <= chance + 0.05
    # places survive: cross-condition nearest neighbour is right more often than before
    def nn_correct(Y):
        a, b = Y[conds == 0], Y[conds == 3]
        d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        return float((d.argmin(0) == np.arange(len(b))).mean())
    assert nn_correct(Xp) >= nn_correct(X)
    record = proj.record()
    assert record["rank_removed"] == proj.rank_removed and record["iterations"] == len(proj.history)


def test_inlp_on_a_condition_free_matrix_removes_nothing():
    X, conds, places = route(cond_scale=0.0, seed=2)
    proj = NullspaceProjection().fit(X, conds, places)
    assert proj.rank_removed == 0
    np.testing.assert_allclose(proj.transform(X), X, rtol=1e-5, atol=1e-5)


def test_a_wide_descriptor_gets_the_probe_of_its_full_space():
    """D > N (EfficientNet-Lite0's 21,952-D map on a few hundred frames): the probe and INLP work
    in the span of the training rows, and give what the full space gives."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import GroupKFold
    from sklearn.preprocessing import StandardScaler

    X, conds, places = route(n_places=60, dim=700, cond_scale=0.15, seed=3)  # 240 frames, 700-D
    acc, _ = condition_probe(X, conds, places)
    full = []
    Z = StandardScaler().fit_transform(X.astype(np.float64))  # over every probed frame: no label used
    for tr, te in GroupKFold(5).split(X, conds, place_groups(places)):
        clf = LogisticRegression(max_iter=2000, random_state=0).fit(Z[tr], conds[tr])
        full.append((clf.predict(Z[te]) == conds[te]).mean())
    assert abs(acc - float(np.mean(full))) < 0.01 and 0.3 < acc
    proj = NullspaceProjection().fit(X, conds, places)
    assert proj.basis.shape == (proj.rank_removed, 700) and proj.rank_removed >= 3
    np.testing.assert_allclose(proj.basis @ proj.basis.T, np.eye(proj.rank_removed), atol=1e-8)
    after, chance = condition_probe(proj.transform(X), conds, places, seed=5)
    assert after <= chance + 0.05


def test_inlp_does_not_empty_a_descriptor_narrower_than_its_block_gaps():
    """32-D, 24 place blocks × 3 condition gaps = 72 gap rows: removing every block's gap would
    remove the whole space (every descriptor equal, as cnn-gem's 256-D on synthetic-weather was
    before the gaps were cut to their leading directions); the places must survive."""
    X, conds, places = route(n_places=240, n_cond=4, dim=32, cond_scale=0.8, seed=4)
    proj = NullspaceProjection().fit(X, conds, places)
    Xp = proj.transform(X)
    assert 0 < proj.rank_removed < 24
    a, b = Xp[conds == 0], Xp[conds == 3]
    d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    assert float((d.argmin(0) == np.arange(len(b))).mean()) > 0.5
    assert condition_probe(Xp, conds, places, seed=2)[0] <= 0.25 + 0.05


def test_transform_before_fit_is_an_error():
    with pytest.raises(RuntimeError):
        NullspaceProjection().transform(np.zeros((2, 3)))


REAL = os.environ.get("VPRBENCH_REAL_DATA")


def nordland_training(method_name, frames):
    """``(X, conditions, places)`` of ``method_name``'s descriptors of the first ``frames`` training
    frames of Nordland dev in summer and winter (place = frame index)."""
    import vprbench

    ds = vprbench.get_dataset(str(Path(REAL) / "nordland_64x32_dev"), train_frames=frames, test_frames=200,
                              tolerance=1)
    method = vprbench.create_method(method_name)
    parts = [method.describe(ds.frames(c, "train", method.input_size, method.color)) for c in ("summer", "winter")]
    X = np.concatenate(parts)
    conds = np.repeat([0, 1], [len(p) for p in parts])
    places = np.concatenate([np.arange(len(p)) for p in parts])
    return X, conds, places


def effnet_missing():
    from vprbench.methods.effnet_lite0 import EffNetLite0

    return EffNetLite0.availability()


@pytest.mark.skipif(not REAL, reason="VPRBENCH_REAL_DATA is not set (CI sets it to ../shared/data)")
@pytest.mark.parametrize("method_name, frames", [("seqslam-sad", 600), ("effnet-lite0", 300)])
def test_inlp_on_real_nordland_descriptors(method_name, frames):
    """Nordland dev training frames (summer, winter), SAD's 2,048-D pixels and EfficientNet-Lite0's
    21,952-D map (wider than its 600 frames): the season is readable before; after INLP a fresh
    grouped probe on held-out places — over all the fitted frames, and on average over the run's
    evenly spaced sample of them (:data:`~vprbench.engine.condition_stage.PROBE_FRAMES` a
    condition, other fold boundaries) and three shifted copies — is within 0.05 of chance, and the
    record says so. Before the fix INLP stopped on its own check after one direction of the
    21,952-D map, and the fresh probe read 0.645 (0.70 on the sample)."""
    if method_name == "effnet-lite0" and effnet_missing():
        pytest.skip(f"effnet-lite0 unavailable: {effnet_missing()}")
    from vprbench.engine.condition_stage import PROBE_FRAMES
    from vprbench.engine.training_descriptors import sample_frames

    X, conds, places = nordland_training(method_name, frames)
    before, chance = condition_probe(X, conds, places)
    assert before > 0.9 and chance == 0.5
    proj = NullspaceProjection().fit(X, conds, places)
    Xp = proj.transform(X)
    after, _ = condition_probe(Xp, conds, places, seed=3)
    sampled = []  # the run's sample, and three neighbours of it: one 200-frame probe varies by ±0.05
    for shift in range(4):
        rows = np.minimum(sample_frames(frames, PROBE_FRAMES) + shift, frames - 1)
        pick = np.concatenate([k * frames + rows for k in (0, 1)])
        sampled.append(condition_probe(Xp[pick], conds[pick], places[pick], seed=4)[0])
    record = proj.record()
    assert after <= chance + 0.05 and np.mean(sampled) <= chance + 0.05, (before, after, sampled, record)
    assert record["at_chance"] and abs(record["probe_after"] - after) < 0.03  # float32 round trip
