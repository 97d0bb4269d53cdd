"""Training diagnostics: the validation slice, retrieval on it, probes, reconstruction baselines,
and what MDFL and BiGAN record (all on training frames)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from experiment_pages import assert_recorded

from vprbench.plugins import diagnostics as diag
from vprbench.plugins.method import TrainSet


def _train(n_places=100, n_cond=2, size=16, seed=0, places=True):
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (n_places, size, size, 3), dtype=np.uint8)
    frames = np.concatenate([np.clip(base.astype(int) + 20 * c, 0, 255).astype(np.uint8) for c in range(n_cond)])
    labels = np.repeat(np.arange(n_cond), n_places)
    pl = np.tile(np.arange(n_places), n_cond) if places else None
    return TrainSet(frames, labels, [f"c{c}" for c in range(n_cond)], pl, "toy")


def test_validation_slice_is_the_last_places_under_every_condition():
    train = _train(100)
    fit, val = diag.validation_split(train, 0.25)
    assert sorted(set(train.places[val])) == list(range(75, 100))
    assert set(train.places[fit]) == set(range(75)) and len(set(fit) & set(val)) == 0
    assert len(val) == 50  # 25 places × 2 conditions
    no_places = _train(100, places=False)
    _, val2 = diag.validation_split(no_places, 0.25)
    np.testing.assert_array_equal(val2, val)  # per-condition order stands in for places
    assert len(diag.validation_split(train, 0.0)[1]) == 0
    assert len(diag.validation_split(_train(40), 0.25)[1]) == 0  # 10 places: shorter than SeqSLAM can score


def test_retrieval_auc_is_one_for_identical_descriptors_and_low_for_shuffled():
    train = _train(60)
    desc = np.tile(np.random.default_rng(1).normal(size=(60, 8)).astype(np.float32), (2, 1))
    perfect = diag.retrieval_auc(desc, train.conditions, train.places, "l2")
    # SeqSLAM (ds=10) cannot score the 5 queries at either end; they stay in the recall denominator
    assert perfect["seqslam"] == pytest.approx(50 / 60) and perfect["single"] == pytest.approx(1.0)
    shuffled = desc.copy()
    shuffled[60:] = shuffled[60:][np.random.default_rng(2).permutation(60)]
    assert diag.retrieval_auc(shuffled, train.conditions, train.places, "l2")["single"] < 0.3


def test_linear_probe_and_reconstruction_baselines():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1], 100)
    separable = np.c_[labels * 5.0 + rng.normal(size=200), rng.normal(size=200)]
    assert diag.linear_probe(separable, labels) == pytest.approx(1.0)
    assert diag.linear_probe(rng.normal(size=(200, 2)), labels) < 0.75
    assert math.isnan(diag.linear_probe(separable, np.zeros(200, int)))
    images = np.stack([np.full((3, 2, 2), -0.5), np.full((3, 2, 2), 0.5)])
    base = diag.reconstruction_baselines(images, np.array([0, 1]))
    assert base["recon_const"] == pytest.approx(0.25) and base["recon_cond_mean"] == pytest.approx(0.0)


def test_mdfl_and_bigan_record_their_diagnostics():
    from vprbench.methods.bigan import BiGAN
    from vprbench.methods.mdfl import MDFL
    from vprbench.methods.mdfl.config import recorded_choices

    train = _train(80, n_cond=2, size=64)
    tiny = dict(stem_width=8, primary_types=1, primary_dim=8, n_capsules=4, capsule_dim=8, decoder_width=8,
                disc_width=8, routing_iters=1, epochs=2, batch_size=32, validation_share=0.3)
    rep = MDFL(tiny, seed=0).fit(train)
    for key in ("val_auc", "recon_mse", "recon_const", "recon_cond_mean", "grad_image_enc", "grad_gan_enc",
                "grad_gan_dec", "grad_cond_enc"):
        assert key in rep.log[-1], key
    assert rep.log[-1]["grad_gan_enc"] == 0.0  # Eq. 9: no adversarial gradient into the encoder
    d = rep.diagnostics
    assert 0 <= d["probe_condition_from_z_G"] <= 1 and 0 <= d["probe_condition_from_z_C"] <= 1
    assert d["validation"]["places"] == 24 and d["validation"]["fit_frames"] == 2 * 56
    assert d["validation"]["profile_choice"] == recorded_choices("quick")["profile"]
    assert d["validation"]["weight_choices"] == recorded_choices("quick")["weights"]
    assert assert_recorded(d["validation"]) == 2  # both name an experiments/ section that names the values
    assert d["swap_image"].dtype == np.uint8 and d["swap_image"].shape[0] > 6 * 64
    brep = BiGAN({"epochs": 1, "batch_size": 32, "latent_dim": 8, "width": 8, "d_hidden": 32,
                  "validation_share": 0.3}, seed=0).fit(train)
    assert "val_auc" in brep.log[-1] and "probe_condition_from_z" not in brep.diagnostics  # quick: no probe
    assert brep.diagnostics["validation"]["auc_seqslam"] == brep.log[-1]["val_auc"]
    full = BiGAN({"profile": "standard", "epochs": 1, "batch_size": 32, "latent_dim": 8, "width": 8, "d_hidden": 32,
                  "validation_share": 0.3}, seed=0).fit(train)
    assert 0 <= full.diagnostics["probe_condition_from_z"] <= 1 and full.diagnostics["probe_chance"] == 0.5
    assert brep.diagnostics["reconstruction_image"].dtype == np.uint8
    assert brep.diagnostics["validation"]["profile_choice"]["chosen_by"] == (
        "experiments/learned-schedules/README.md#bigan-quick")


@pytest.mark.parametrize("profile,retrievals,probes", [("quick", 3, 0), ("standard", 4, 1)])
def test_bigans_quick_diagnostic_work_is_bounded(profile, retrievals, probes, monkeypatch):
    """BiGAN, 3 epochs scored every 2 (``diagnostics_every``; the last always): under ``quick`` one
    retrieval on the slice's raw pixels and one per scored epoch (2, 3), the final record reusing
    the last, no probe; ``standard`` (every epoch scored) adds the probe."""
    from vprbench.methods.bigan import BiGAN

    calls = {"retrieval_auc": 0, "linear_probe": 0}
    for name in calls:
        original = getattr(diag, name)
        monkeypatch.setattr(diag, name, lambda *a, _f=original, _n=name, **k: calls.__setitem__(_n, calls[_n] + 1) or _f(*a, **k))
    train = _train(80, n_cond=2, size=64)
    every = 2 if profile == "quick" else 1
    BiGAN({"profile": profile, "epochs": 3, "batch_size": 32, "latent_dim": 8, "width": 8, "d_hidden": 32,
           "validation_share": 0.3, "diagnostics_every": every}, seed=0).fit(train)
    assert calls == {"retrieval_auc": retrievals, "linear_probe": probes}
