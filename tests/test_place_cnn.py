"""The trained-here baseline ``cnn-gem``: config validation, the network heads, training that learns
places, determinism, resume, checkpoints readable with ``weights_only=True``, and refusals."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from experiment_pages import assert_recorded

from vprbench import TrainSet, create_method
from vprbench.errors import ConfigError, MethodError
from vprbench.methods.place_cnn import PROFILES, PlaceCNNConfig, PlaceCNNMethod
from vprbench.methods.place_cnn.config import CHOICES, profile_choice
from vprbench.methods.place_cnn.model import GeM, NetVLAD, PlaceCNN
from vprbench.methods.place_loss import PlaceBatchSampler

TINY = dict(width=4, descriptor_dim=16, places_per_batch=4, epochs=1, validation_share=0.0)


def route_train_set(n_places: int = 24, n_conditions: int = 2, seed: int = 0) -> TrainSet:
    """A route whose places have their own coarse texture; each condition shifts the colours and
    adds noise, so only place-specific structure survives across conditions."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 200, (n_places, 8, 8, 3))
    frames, labels, places = [], [], []
    for c in range(n_conditions):
        shift = rng.integers(-40, 40, 3)
        noisy = texture + shift + rng.integers(0, 30, texture.shape)
        big = np.repeat(np.repeat(noisy, 8, axis=1), 8, axis=2)
        frames.append(np.clip(big, 0, 255).astype(np.uint8))
        labels.append(np.full(n_places, c))
        places.append(np.arange(n_places))
    return TrainSet(np.concatenate(frames), np.concatenate(labels).astype(np.int64),
                    [f"c{i}" for i in range(n_conditions)], np.concatenate(places), "route")


def test_profiles_fill_unset_fields_and_strings_are_typed():
    quick, standard = PlaceCNNConfig(), PlaceCNNConfig(profile="standard")
    assert quick.epochs == PROFILES["quick"]["epochs"] and standard.epochs == PROFILES["standard"]["epochs"]
    m = create_method("cnn-gem", {"profile": "paper", "epochs": "3", "mining": "false"})
    assert m.config.epochs == 3 and m.config.places_per_batch == PROFILES["paper"]["places_per_batch"]
    assert m.config.mining is False
    assert create_method("cnn-gem").fingerprint() != create_method("cnn-gem", {"profile": "standard"}).fingerprint()


@pytest.mark.parametrize("field,value,words", [
    ("lr", 0, "lr"), ("places_per_batch", 1, "places_per_batch"), ("epochs", 0, "epochs"),
    ("head", "vlad", "head"), ("ms_beta", -1, "ms_beta"), ("validation_share", 0.6, "validation_share"),
    ("miner_epsilon", 3, "miner_epsilon"), ("profile", "fast", "profile"), ("width", "wide", "width"),
])
def test_bad_values_are_one_line_config_errors(field, value, words):
    with pytest.raises(ConfigError, match=words) as e:
        create_method("cnn-gem", {field: value})
    assert "\n" not in str(e.value)


def test_netvlad_needs_descriptor_dim_divisible_by_clusters():
    with pytest.raises(ConfigError, match="multiple of vlad_clusters=8"):
        PlaceCNNConfig(head="netvlad", descriptor_dim=100)


@pytest.mark.parametrize("head", ["gem", "netvlad"])
def test_heads_give_unit_descriptors_of_the_configured_length(head):
    net = PlaceCNN(PlaceCNNConfig(width=4, head=head, descriptor_dim=32, vlad_clusters=4)).eval()
    with torch.no_grad():
        d = net(torch.randn(3, 3, 64, 64))
    assert d.shape == (3, 32)
    torch.testing.assert_close(d.norm(dim=1), torch.ones(3))


def test_gem_is_the_generalised_mean_and_netvlad_sums_weighted_residuals():
    gem = GeM(2, 2, p=3.0)
    x = torch.rand(1, 2, 3, 3) + 0.1
    pooled = (x.pow(3).mean(dim=(2, 3))).pow(1 / 3)
    torch.testing.assert_close(gem.fc(pooled) / gem.fc(pooled).norm(), gem(x))
    vlad = NetVLAD(3, 4, clusters=2)
    local = torch.nn.functional.normalize(vlad.reduce(x.repeat(1, 2, 1, 1)[:, :3]), dim=1).flatten(2)[0]  # (D, N)
    soft = vlad.assign(local.T[:, :, None, None]).flatten(1).softmax(dim=1)  # (N, K)
    resid = torch.stack([(soft[:, k:k + 1] * (local.T - vlad.centroids[k])).sum(0) for k in range(2)])
    expect = torch.nn.functional.normalize(torch.nn.functional.normalize(resid, dim=1).flatten(), dim=0)
    torch.testing.assert_close(vlad(x.repeat(1, 2, 1, 1)[:, :3])[0], expect, rtol=1e-5, atol=1e-6)


def test_training_learns_places_across_conditions():
    train = route_train_set(n_places=24)
    m = PlaceCNNMethod({**TINY, "width": 8, "epochs": 30, "lr": 3e-3}, seed=0)

    def nn_accuracy() -> float:
        d = m.describe(train.frames)
        a, b = d[train.conditions == 0], d[train.conditions == 1]
        return float(((a @ b.T).argmax(1) == np.arange(len(a))).mean())

    m._build()
    before = nn_accuracy()
    m.fit(train)
    log = m.training_log
    assert log[-1]["loss"] < log[0]["loss"]
    assert {"loss", "pos_pairs", "neg_pairs", "active", "grad_norm", "gem_p"} <= set(log[0])
    after = nn_accuracy()
    assert after >= 0.5 and after > before + 0.2, (before, after)


@pytest.fixture(scope="module")
def trained() -> tuple[PlaceCNNMethod, TrainSet]:
    train = route_train_set()
    m = PlaceCNNMethod({**TINY, "epochs": 2}, seed=3)
    m.fit(train)
    return m, train


def test_same_seed_same_model_other_seed_another(trained):
    m, train = trained
    again = PlaceCNNMethod({**TINY, "epochs": 2}, seed=3)
    again.fit(train)
    np.testing.assert_array_equal(again.describe(train.frames[:8]), m.describe(train.frames[:8]))
    other = PlaceCNNMethod({**TINY, "epochs": 2}, seed=4)
    other.fit(train)
    assert not np.allclose(other.describe(train.frames[:8]), m.describe(train.frames[:8]))


def test_checkpoint_loads_with_weights_only(trained, tmp_path):
    m, train = trained
    path = tmp_path / "cnn.pt"
    torch.save(m.state_dict(), path)
    state = torch.load(path, weights_only=True)
    fresh = PlaceCNNMethod.from_checkpoint(path)
    np.testing.assert_array_equal(fresh.describe(train.frames[:6]), m.describe(train.frames[:6]))
    assert fresh.training_log == m.training_log and fresh.condition_names == train.condition_names
    with pytest.raises(MethodError, match="width"):
        PlaceCNNMethod({**TINY, "epochs": 2, "width": 8}).load_state_dict(state)
    with pytest.raises(MethodError, match="not a cnn-gem checkpoint"):
        PlaceCNNMethod(TINY).load_state_dict({"method": "mdfl", "format": 2})


def test_interrupted_training_resumes_to_the_same_model(tmp_path, monkeypatch):
    train = route_train_set()
    cfg = {**TINY, "epochs": 3}
    straight = PlaceCNNMethod(cfg, seed=1)
    straight.fit(train)
    original = PlaceBatchSampler.batches
    calls = {"n": 0}

    def crash_in_third_epoch(self, generator):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, generator)

    monkeypatch.setattr(PlaceBatchSampler, "batches", crash_in_third_epoch)
    with pytest.raises(KeyboardInterrupt):
        PlaceCNNMethod(cfg, seed=1).fit(train, workdir=tmp_path)
    monkeypatch.setattr(PlaceBatchSampler, "batches", original)
    assert (tmp_path / "partial.pt").is_file()
    resumed = PlaceCNNMethod(cfg, seed=1)
    report = resumed.fit(train, workdir=tmp_path)
    assert len(resumed.training_log) == 3 and report.resumed_seconds > 0
    np.testing.assert_array_equal(resumed.describe(train.frames[:4]), straight.describe(train.frames[:4]))


def test_diagnostics_record_validation_probe_and_choice():
    train = route_train_set(n_places=200)
    m = PlaceCNNMethod({**TINY, "validation_share": 0.15, "max_batches": 2}, seed=0)
    report = m.fit(train)
    val = report.diagnostics["validation"]
    assert val["places"] == 30 and val["fit_frames"] == 2 * 170
    assert 0 <= val["auc_seqslam"] <= 1 and 0 <= val["pixels_auc_seqslam"] <= 1
    assert val["profile"] == "quick" and val["profile_choice"] == profile_choice("quick") and val["choices"] == CHOICES
    assert val["profile_choice"]["schedule"] == PROFILES["quick"]
    assert assert_recorded(val) == 2  # the profile's and the defaults' experiments/ sections name these values
    assert "probe_condition_from_z" not in report.diagnostics  # quick: no probe (PROBE)
    assert "val_auc" in m.training_log[0] and val["auc_seqslam"] == m.training_log[-1]["val_auc"]
    full = PlaceCNNMethod({**TINY, "profile": "standard", "validation_share": 0.15, "max_batches": 2}, seed=0).fit(train)
    assert 0 <= full.diagnostics["probe_condition_from_z"] <= 1 and full.diagnostics["probe_chance"] == 0.5
    assert full.diagnostics["validation"]["auc_seqslam"] == val["auc_seqslam"]  # the same weights, the same score


@pytest.mark.parametrize("profile,retrievals,probes,described", [("quick", 2, 0, 1), ("standard", 4, 1, 3)])
def test_the_quick_profiles_diagnostic_work_is_bounded(profile, retrievals, probes, described, monkeypatch):
    """Under ``quick`` (the default run's) the diagnostics of a 3-epoch fit are one retrieval on the
    validation slice's raw pixels and one on its descriptors (the last epoch's, reused by the final
    record), no probe, and each validation frame described once; ``standard`` keeps the per-epoch
    curve and the probe (the slice described after every epoch, the probe frames once more)."""
    from vprbench.plugins import diagnostics as diag

    calls = {"retrieval_auc": 0, "linear_probe": 0}
    for name in calls:
        original = getattr(diag, name)
        monkeypatch.setattr(diag, name, lambda *a, _f=original, _n=name, **k: calls.__setitem__(_n, calls[_n] + 1) or _f(*a, **k))
    frames_described = []
    describe = PlaceCNNMethod.describe
    monkeypatch.setattr(PlaceCNNMethod, "describe", lambda self, f: frames_described.append(len(f)) or describe(self, f))
    train = route_train_set(n_places=200)
    PlaceCNNMethod({**TINY, "profile": profile, "validation_share": 0.15, "epochs": 3, "max_batches": 2}, seed=0).fit(train)
    n_val = 2 * 30  # 30 validation places under two conditions
    assert calls == {"retrieval_auc": retrievals, "linear_probe": probes}
    assert frames_described.count(n_val) == described
    assert sum(frames_described) == described * n_val + probes * 2 * 170


def test_refusals_are_one_line():
    train = route_train_set()
    train.places = None
    with pytest.raises(MethodError, match="gives no places") as e:
        PlaceCNNMethod(TINY).fit(train)
    one = TrainSet(np.zeros((8, 64, 64, 3), np.uint8), np.zeros(8, np.int64), ["a"], np.arange(8), "one")
    with pytest.raises(MethodError, match="at least two conditions"):
        PlaceCNNMethod(TINY).fit(one)
    with pytest.raises(MethodError, match=r"\(N, 64, 64, 3\)"):
        PlaceCNNMethod(TINY).fit(TrainSet(np.zeros((4, 32, 32, 3), np.uint8), np.zeros(4, np.int64), ["a", "b"]))
    with pytest.raises(MethodError, match="places_per_batch=40"):
        PlaceCNNMethod({**TINY, "places_per_batch": 40}).fit(route_train_set())
    with pytest.raises(MethodError, match="fit"):
        PlaceCNNMethod(TINY).describe(np.zeros((1, 64, 64, 3), np.uint8))
    assert "\n" not in str(e.value)


def test_quick_scores_the_validation_slice_after_the_last_epoch_only_and_trains_the_same_weights():
    """The quick profile (the default run's) spends no retrieval on the slice before the last epoch;
    standard keeps the per-epoch curve. The same explicit schedule under either profile trains the
    same weights: validation draws no random number that training uses."""
    train = route_train_set(n_places=200)
    runs = {}
    for profile in ("quick", "standard"):
        m = PlaceCNNMethod({**TINY, "profile": profile, "validation_share": 0.15, "epochs": 3, "max_batches": 2,
                            "places_per_batch": 4}, seed=0)
        m.fit(train)
        runs[profile] = m
    assert ["val_auc" in row for row in runs["quick"].training_log] == [False, False, True]
    assert ["val_auc" in row for row in runs["standard"].training_log] == [True, True, True]
    assert runs["quick"].training_log[-1]["val_auc"] == runs["standard"].training_log[-1]["val_auc"]
    np.testing.assert_array_equal(runs["quick"].describe(train.frames), runs["standard"].describe(train.frames))
