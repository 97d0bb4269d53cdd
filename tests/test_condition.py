"""Condition leakage and its removal (vprbench.plugins.condition): the probe reads a linearly encoded
condition and only that; INLP leaves a fresh probe on held-out places within 0.05 of chance, on a
matrix built to carry the condition and on real Nordland descriptors."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from vprbench.plugins.condition import (NullspaceProjection, chance_level, condition_probe, held_out_blocks,
                                        place_groups)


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


def test_inlp_brings_a_probe_on_held_out_places_to_chance_both_sides_and_keeps_the_places():
    """A condition linearly readable at 1.0: after INLP the held-out probe (its stopping rule) and a
    fresh probe on places the fit was never given are within 0.05 of chance, above AND below.
    Before the cross-fitting the projection's own reading was taken on the frames it was fitted
    on, and its mean gaps per block pushed a fresh probe there below chance."""
    X, conds, places = route(n_places=320, seed=1)
    unseen = (places // 10) % 4 == 3  # every fourth block of places: never given to the fit
    proj = NullspaceProjection(seed=0).fit(X[~unseen], conds[~unseen], places[~unseen])
    assert proj.rank_removed >= 3 and proj.history[0] > 0.9
    record = proj.record()
    assert abs(record["probe_after"] - 0.25) <= 0.05 and record["at_chance"] is True  # here from either side
    assert record["held_out_blocks"] == proj.held_out and len(proj.held_out) == 8  # every third of 24 blocks
    assert record["frames_fitted"] + record["frames_held_out"] == int((~unseen).sum())
    assert record["frames_held_out"] == 4 * 10 * len(proj.held_out)
    assert record["rank_removed"] == proj.rank_removed and record["iterations"] == len(proj.history) - 1
    Xp = proj.transform(X)
    assert Xp.shape == X.shape and Xp.dtype == np.float32
    acc, chance = condition_probe(Xp[unseen], conds[unseen], places[unseen], seed=7)  # a fresh probe
    assert chance == 0.25 and abs(acc - chance) <= 0.05, (acc, record)
    # places survive: cross-condition nearest neighbour is right more often than before
    def nn_correct(Y):
        a, b = Y[conds == 0], Y[conds == 3]
        d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        return float((d.argmin(0) == np.arange(len(b))).mean())
    assert nn_correct(Xp) >= nn_correct(X)


def test_the_held_out_blocks_are_every_third_from_the_seed_and_never_fitted():
    g = place_groups(np.arange(90))  # 9 blocks
    assert held_out_blocks(g, seed=0).tolist() == [0, 3, 6]
    assert held_out_blocks(g, seed=1).tolist() == [2, 5, 8]
    X, conds, places = route(n_places=90, dim=16, seed=5)
    proj = NullspaceProjection(seed=1).fit(X, conds, places)
    fitted = ~np.isin(place_groups(places), [2, 5, 8])
    np.testing.assert_allclose(proj.mean, X[fitted].astype(np.float64).mean(axis=0))  # the held-out frames: not in it


def test_inlp_that_cannot_reach_chance_says_so():
    """One removal allowed on a condition spread over many directions: the record says
    ``at_chance`` false, with the held-out reading of the projection it keeps."""
    X, conds, places = route(seed=1)
    proj = NullspaceProjection(max_iterations=0, mean_gaps=False).fit(X, conds, places)
    record = proj.record()
    assert record["at_chance"] is False and record["rank_removed"] == 0 and record["probe_after"] > 0.9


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

    X, conds, places = route(n_places=150, dim=700, cond_scale=0.15, seed=3)  # 600 frames, 700-D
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
    record = proj.record()  # the held-out blocks' probe, in the rows' span too; honest either way
    assert proj.probe_after < proj.history[0] and record["at_chance"] == (proj.probe_after - 0.25 <= 0.05)
    # the span kept: the fitted frames' (400 of them, centred: rank 399 of 700); the removed directions lie in
    # it, and what lies outside it, where the fit never saw the condition, is dropped from any descriptor
    assert proj.span.shape == (proj.frames_fitted - 1, 700) and record["span_rank"] == proj.frames_fitted - 1
    np.testing.assert_allclose(proj.basis @ proj.span.T @ proj.span, proj.basis, atol=1e-8)
    v = np.random.default_rng(0).normal(size=700)
    v -= proj.span.T @ (proj.span @ v)
    np.testing.assert_allclose(proj.transform((proj.mean + v * proj.scale)[None]), proj.mean[None].astype(np.float32),
                               rtol=1e-5, atol=1e-4)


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


def test_too_few_place_blocks_to_hold_out_removes_nothing_and_says_why():
    X, conds, places = route(n_places=60, dim=16, seed=3)  # 6 blocks: 2 held out, a probe needs 5
    record = NullspaceProjection().fit(X, conds, places).record()
    assert record["rank_removed"] == 0 and record["at_chance"] is False and record["probe_after"] is None
    assert record["reason"] == "2 held-out place blocks (of 6, 10 places each): a grouped probe needs 5"


def test_transform_before_fit_is_an_error():
    with pytest.raises(RuntimeError):
        NullspaceProjection().transform(np.zeros((2, 3)))


REAL = os.environ.get("VPRBENCH_REAL_DATA")


def nordland_training(method_name):
    """``(X, conditions, places)`` of ``method_name``'s descriptors of Nordland dev's training frames
    in summer and winter, split as docs/condition-invariance.md's runs split it (the last 1000
    frames the test split, ±1: the first 788 of each season; place = frame index)."""
    import vprbench

    ds = vprbench.get_dataset(str(Path(REAL) / "nordland_64x32_dev"), test_frames=1000, tolerance=1)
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
@pytest.mark.parametrize("method_name", ["seqslam-sad", "effnet-lite0"])
def test_inlp_on_real_nordland_descriptors_reads_chance_on_places_it_never_saw(method_name):
    """Nordland dev training frames (summer, winter; SAD's 2,048-D pixels, EfficientNet-Lite0's
    21,952-D map): the season is readable before. Each quarter of the place blocks (every fourth)
    in turn is never given to INLP; fitted on the rest, the projection's own held-out reading
    (``probe_after``; where it did not get there in 50 removals, ``at_chance`` is false: one
    quarter of SAD's, 0.62) and a fresh grouped probe on that quarter, averaged over the four (one
    probe of 20 blocks varies by several points), are within 0.05 of chance on BOTH sides (the
    fresh probe's mean; the held-out reading: at most 0.05 above chance, as ``at_chance`` says).
    Before the cross-fitting (seqslam-sad) the recorded reading was 0.315 (the quarter measured;
    0.296 fitted on every frame): below chance, the per-block mean gaps equalised over the frames
    it was read on; the never-seen quarters read 0.552 on average. After: held-out 0.62 (not at
    chance, said so) / 0.52 / 0.46 / 0.51, never seen 0.52 / 0.64 / 0.43 / 0.57, mean 0.541.
    EfficientNet-Lite0 before INLP_VERSION 4 (no span kept, ``C = 1``): held out 0.585-0.69, never
    seen 0.44-0.68, mean 0.566 (an expected failure); with the span and ``C = 1e-4``: held out
    0.500 / 0.537 / 0.480 / 0.522, never seen 0.573 / 0.517 / 0.478 / 0.584, mean 0.538 (measured by
    the same procedure on cached matrices, docs/condition-invariance.md). INLP_VERSION 5 (a reading below
    chance stops the fit; ``at_chance``: at most 0.05 above chance): SAD held out 0.597 (not at chance) /
    0.512 / 0.438 / 0.495, never seen 0.495 / 0.637 / 0.422 / 0.557, mean 0.528; EfficientNet-Lite0 held
    out 0.500 / 0.522 / 0.460 / 0.517, never seen 0.570 / 0.520 / 0.445 / 0.577, mean 0.528."""
    if method_name == "effnet-lite0" and effnet_missing():
        pytest.skip(f"effnet-lite0 unavailable: {effnet_missing()}")
    X, conds, places = nordland_training(method_name)
    before, chance = condition_probe(X, conds, places)
    assert before > 0.9 and chance == 0.5
    unseen_readings, records = [], []
    for quarter in range(4):
        unseen = (places // 10) % 4 == quarter
        proj = NullspaceProjection().fit(X[~unseen], conds[~unseen], places[~unseen])
        records.append(proj.record())
        unseen_readings.append(condition_probe(proj.transform(X[unseen]), conds[unseen], places[unseen], seed=3)[0])
    after = [r["probe_after"] for r in records]
    assert all(r["at_chance"] == (a - chance <= 0.05) for a, r in zip(after, records)), records  # honest
    assert sum(r["at_chance"] for r in records) >= 3, (after, records)
    assert abs(np.mean(unseen_readings) - chance) <= 0.05, (unseen_readings, after)


def script_held_out_readings(monkeypatch, readings, chance=0.5):
    """INLP's held-out probe reads ``readings`` in turn (chance ``chance``); the classifiers whose
    directions it removes stay real."""
    import vprbench.plugins.condition as cond

    readings, real = iter(readings), cond.grouped_probe

    def scripted(Z, y, g, *, seed=0, folds=5, directions=False, C=1.0):
        if directions:
            return real(Z, y, g, seed=seed, folds=folds, directions=True, C=C)
        return next(readings), chance, None

    monkeypatch.setattr(cond, "grouped_probe", scripted)


def test_inlp_stops_after_patience_removals_that_bring_it_no_nearer_chance(monkeypatch):
    """Held-out readings 0.9, 0.7, 0.6, then never nearer chance: the fit stops after ``patience``
    (10) such removals instead of running all 50, and keeps the projection read at 0.6 (2 removals)."""
    script_held_out_readings(monkeypatch, [0.9, 0.7, 0.6] + [0.65, 0.62, 0.7, 0.61, 0.64] * 2 + [0.55] * 50)
    X, conds, places = route(seed=1, dim=512)  # room for 13 removals of 20 directions (128-D is spent after 6)
    proj = NullspaceProjection(C=1.0).fit(X, conds, places)  # C = 1 / D finds nothing left after 8: it stops there
    assert proj.history == [0.9, 0.7, 0.6] + [0.65, 0.62, 0.7, 0.61, 0.64] * 2
    assert proj.chosen == 2 and proj.probe_after == 0.6 and not proj.record()["at_chance"]


def test_a_held_out_reading_below_chance_stops_the_fit(monkeypatch):
    """Held-out readings 0.95, then 0.38 (chance 0.5), then climbing back: the fit stops at 0.38 and
    keeps the one removal. INLP_VERSION 4 took below chance as not there yet and removed on until a
    reading came within 0.025 of chance from below: on MDFL's synthetic-weather descriptors 232 and
    252 of 253 directions (AUC 0.374 -> 0.357 and 0.401 -> 0.007, seeds 0 and 2)."""
    script_held_out_readings(monkeypatch, [0.95, 0.38, 0.42, 0.45, 0.49, 0.5] + [0.5] * 50)
    X, conds, places = route(seed=1)
    proj = NullspaceProjection().fit(X, conds, places)
    record = proj.record()
    assert proj.history == [0.95, 0.38] and proj.chosen == 1 and 0 < proj.rank_removed < 128
    assert record["at_chance"] is True and record["probe_after"] == 0.38 and record["iterations"] == 1


def test_a_cached_projection_transforms_to_the_fresh_fits_bytes(tmp_path, monkeypatch):
    """D > N, so the span kept is narrower than the descriptor: the projection written to the cache
    and read back (what a second run or a resume uses, for its projected descriptors and its probe
    after removal) gives the fresh fit's bytes. A float32 copy of the span did not."""
    from vprbench.engine.condition_stage import _load_projection, _save_projection

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    X, conds, places = route(n_places=150, dim=700, cond_scale=0.15, seed=3)
    proj = NullspaceProjection().fit(X, conds, places)
    assert 0 < len(proj.span) < 700
    _save_projection(tmp_path / "inlp", proj, proj.record())
    back, record = _load_projection(tmp_path / "inlp")
    assert record == proj.record()
    assert proj.transform(X).tobytes() == back.transform(X).tobytes()
