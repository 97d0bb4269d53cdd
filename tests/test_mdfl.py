"""Tests of the MDFL method: capsule layer (Eq. 2–5), losses (Eq. 8–14), training, checkpoints.

Most tests use a tiny configuration (:data:`TINY`) so the file runs in seconds; the one training
test on the built-in synthetic data uses a small slice of it.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from vprbench import TrainSet, create_method
from vprbench.errors import ConfigError, MethodError
from vprbench.methods.mdfl import MDFL, MDFLConfig, PROFILES
from vprbench.methods.mdfl.capsules import VladCapsuleLayer, squash
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import TERMS, joint_loss
from mdfl_terms import generator_terms
from vprbench.methods.mdfl.trainer import Trainer

#: A small network with every part of the real one (fast enough for unit tests).
TINY = dict(stem_width=8, primary_types=1, primary_dim=8, n_capsules=4, capsule_dim=8,
            decoder_width=8, disc_width=8, batch_size=16, epochs=1)


def random_train_set(n_per_condition: int = 16, n_conditions: int = 3, seed: int = 0) -> TrainSet:
    """Frames whose mean colour depends on the condition (so the classifier has something to learn)."""
    rng = np.random.default_rng(seed)
    frames, labels = [], []
    for c in range(n_conditions):
        base = rng.integers(0, 255, (n_per_condition, 64, 64, 3)) // 3 + 60 * c
        frames.append(np.clip(base, 0, 255).astype(np.uint8))
        labels.append(np.full(n_per_condition, c))
    return TrainSet(np.concatenate(frames), np.concatenate(labels).astype(np.int64),
                    [f"c{i}" for i in range(n_conditions)], dataset="random")


# ------------------------------------------------------------------------------ capsule layer
def test_routing_shapes_and_assignment_sums_to_one():
    torch.manual_seed(0)
    layer = VladCapsuleLayer(n_inputs=20, d_in=6, n_capsules=5, d_out=7, routing_iters=3)
    v, q = layer(torch.randn(4, 20, 6))
    assert v.shape == (4, 5, 7)
    assert q.shape == (4, 20, 5)
    assert torch.all(q >= 0)
    torch.testing.assert_close(q.sum(dim=2), torch.ones(4, 20))
    # routing moved the assignment away from uniform (1 iteration would leave it at 1/K)
    assert (q - 1 / 5).abs().max() > 1e-3
    assert torch.all(v.norm(dim=2) < 1)  # Sabour squash keeps capsule lengths below 1


def test_one_routing_iteration_is_uniform_vlad_of_residuals():
    torch.manual_seed(1)
    layer = VladCapsuleLayer(n_inputs=10, d_in=3, n_capsules=4, d_out=5, routing_iters=1, squash_kind="none")
    x = torch.randn(2, 10, 3)
    v, q = layer(x)
    torch.testing.assert_close(q, torch.full((2, 10, 4), 0.25))
    r = layer.residual(layer.mapping(x))
    torch.testing.assert_close(v, 0.25 * r.sum(dim=1))  # Eq. 5 with Q_k = 1/K


def test_residual_is_mapping_minus_its_mean_over_clusters():
    torch.manual_seed(2)
    layer = VladCapsuleLayer(n_inputs=6, d_in=3, n_capsules=4, d_out=2)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(2, 6, 3)
    f = layer.mapping(x)
    # f(x_i, μ_k) = W_ik x_i + b_k, written out for one entry
    b, i, k = 1, 4, 2
    torch.testing.assert_close(f[b, i, k], layer.weight[i, k] @ x[b, i] + layer.bias[k])
    r = layer.residual(f)
    torch.testing.assert_close(r[b, i, k], f[b, i, k] - f[b, i].mean(dim=0))
    torch.testing.assert_close(r.sum(dim=2), torch.zeros(2, 6, 2), atol=1e-6, rtol=0)


def test_residuals_in_one_product_equal_mapping_minus_mean_and_chunks_route_alike(monkeypatch):
    """The fused residual (W − mean_k W) x + (b − mean_k b) is Eq. 3's f − mean_k f, and routing in
    chunks of frames gives what routing the whole batch gives."""
    from vprbench.methods.mdfl import capsules

    torch.manual_seed(3)
    layer = VladCapsuleLayer(n_inputs=12, d_in=4, n_capsules=5, d_out=3, routing_iters=3)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(7, 12, 4)
    reference = layer.residual(layer.mapping(x))  # (B, N, K, d_out)
    torch.testing.assert_close(layer.residuals(x).permute(1, 0, 2, 3), reference, rtol=1e-5, atol=1e-6)
    monkeypatch.setattr(capsules, "ROUTING_CHUNK", 3)
    v3, q3 = layer(x)
    monkeypatch.setattr(capsules, "ROUTING_CHUNK", 64)
    v, q = layer(x)
    torch.testing.assert_close(v3, v)
    torch.testing.assert_close(q3, q)
    assert q.shape == (7, 12, 5) and v.shape == (7, 5, 3)


def test_squash_lengths():
    s = torch.tensor([[3.0, 4.0], [0.0, 0.0]])
    out = squash(s)
    torch.testing.assert_close(out[0].norm(), torch.tensor(25.0 / 26.0))
    torch.testing.assert_close(out[1], torch.zeros(2))
    torch.testing.assert_close(squash(s, "unit")[0].norm(), torch.tensor(1.0))


# -------------------------------------------------------------------------------------- losses
def test_every_loss_term_is_finite_and_non_negative():
    cfg = MDFLConfig(**TINY)
    torch.manual_seed(0)
    net = MDFLNet(cfg, d_c=3, n_classes=3)
    x = torch.rand(8, 3, 64, 64) * 2 - 1
    y = torch.tensor([0, 1, 2, 0, 1, 2, 0, 1])
    losses, extras = generator_terms(net, x, y, cfg, terms=TERMS)
    assert set(losses) == set(TERMS)
    for name, value in losses.items():
        assert value.ndim == 0 and torch.isfinite(value) and value >= 0, name
    assert extras["x_hat"].shape == x.shape and extras["logits"].shape == (8, 3)
    joint = joint_loss(losses, cfg)
    torch.testing.assert_close(joint, sum(losses.values()))  # Eq. 14 with unit weights
    for kind in ("cosine", "l1"):
        cfg2 = MDFLConfig(**TINY, feature_loss=kind, image_loss="l1")
        losses2, _ = generator_terms(net, x, y, cfg2, terms=("feature", "image"))
        assert all(torch.isfinite(v) and v >= 0 for v in losses2.values())


def test_zero_weight_switches_a_term_off():
    cfg = MDFLConfig(**TINY, w_gan=0, w_feature=0)
    net = MDFLNet(cfg, d_c=2, n_classes=2)
    losses, _ = generator_terms(net, torch.zeros(2, 3, 64, 64), torch.tensor([0, 1]), cfg)
    assert set(losses) == {"cond", "image"}
    step = Trainer(net, cfg, torch.device("cpu")).step(torch.zeros(2, 3, 64, 64), torch.tensor([0, 1]))
    assert "disc" not in step and "gan" not in step and "feature" not in step


def test_z_split_into_z_g_and_trailing_z_c():
    cfg = MDFLConfig(**TINY)
    net = MDFLNet(cfg, d_c=3, n_classes=3).eval()
    enc = net.encoder(torch.rand(2, 3, 64, 64))
    assert enc.z.shape == (2, cfg.z_dim)
    torch.testing.assert_close(torch.cat([enc.z_g, enc.z_c], dim=1), enc.z)
    assert enc.z_c.shape == (2, 3)


# -------------------------------------------------------------------------------------- config
def test_profile_fills_unset_fields_and_set_strings_are_coerced():
    quick, paper = MDFLConfig(), MDFLConfig(profile="paper")
    assert quick.epochs == PROFILES["quick"]["epochs"] and paper.epochs == PROFILES["paper"]["epochs"]
    m = create_method("mdfl", {"profile": "paper", "epochs": "3", "w_gan": "0"})
    assert m.config.epochs == 3 and m.config.batch_size == PROFILES["paper"]["batch_size"]
    assert m.config.w_gan == 0.0
    assert create_method("mdfl").fingerprint() != create_method("mdfl", {"profile": "paper"}).fingerprint()


def test_bad_config_values_raise_config_error():
    with pytest.raises(ConfigError, match="profile"):
        MDFLConfig(profile="fast")
    with pytest.raises(ConfigError, match="descriptor"):
        MDFLConfig(descriptor="zz")
    with pytest.raises(ConfigError, match="epochs"):
        create_method("mdfl", {"epochs": "many"})
    with pytest.raises(ConfigError, match="every loss weight is 0"):
        MDFLConfig(w_feature=0, w_gan=0, w_cond=0, w_image=0)


# --------------------------------------------------------------------------- fit and describe
@pytest.fixture(scope="module")
def trained() -> tuple[MDFL, TrainSet]:
    train = random_train_set()
    m = MDFL(TINY, seed=3)
    m.fit(train)
    return m, train


def test_describe_before_fit_is_a_clear_error():
    with pytest.raises(MethodError, match="fit"):
        MDFL(TINY).describe(np.zeros((1, 64, 64, 3), np.uint8))


def test_fit_rejects_wrong_frames_and_single_condition():
    with pytest.raises(MethodError, match="64, 64, 3"):
        MDFL(TINY).fit(TrainSet(np.zeros((4, 32, 32, 3), np.uint8), np.zeros(4, np.int64), ["a", "b"]))
    with pytest.raises(MethodError, match="two conditions"):
        MDFL(TINY).fit(TrainSet(np.zeros((4, 64, 64, 3), np.uint8), np.zeros(4, np.int64), ["a"]))


def test_descriptor_is_z_g_float32_and_batch_independent(trained):
    m, train = trained
    d = m.describe(train.frames[:5])
    cfg = m.config
    assert d.dtype == np.float32 and d.shape == (5, cfg.z_dim - 3)
    assert m.descriptor_bytes == 4 * (cfg.z_dim - 3)
    np.testing.assert_allclose(m.describe(train.frames[2:3]), d[2:3], rtol=1e-5, atol=1e-6)
    z = m.encode(train.frames[:5])
    np.testing.assert_array_equal(z[:, :-3], d)
    assert m.training_log and {"joint", "cond", "image", "gan", "feature", "cond_acc", "disc"} <= set(m.training_log[0])


def test_same_seed_same_descriptors(trained):
    m, train = trained
    again = MDFL(TINY, seed=3)
    again.fit(train)
    np.testing.assert_array_equal(again.describe(train.frames[:8]), m.describe(train.frames[:8]))
    other = MDFL(TINY, seed=4)
    other.fit(train)
    assert not np.allclose(other.describe(train.frames[:8]), m.describe(train.frames[:8]))


def test_checkpoint_round_trip(trained, tmp_path):
    m, train = trained
    path = tmp_path / "mdfl.pt"
    torch.save(m.state_dict(), path)
    state = torch.load(path, weights_only=True)  # plain tensors and Python values only
    fresh = MDFL(TINY, seed=3)
    fresh.load_state_dict(state)
    np.testing.assert_array_equal(fresh.describe(train.frames[:6]), m.describe(train.frames[:6]))
    assert fresh.training_log == m.training_log and fresh.condition_names == train.condition_names
    as_z = MDFL.from_checkpoint(path, descriptor="z")
    assert as_z.describe(train.frames[:2]).shape == (2, m.config.z_dim)
    with pytest.raises(MethodError, match="capsule_dim"):
        MDFL({**TINY, "capsule_dim": 4}).load_state_dict(state)


def test_test_metrics_reports_condition_accuracy(trained):
    m, train = trained
    by_cond = {name: train.frames[train.conditions == i] for i, name in enumerate(train.condition_names)}
    out = m.test_metrics(by_cond)
    assert 0.0 <= out["condition_accuracy"] <= 1.0
    assert set(out) == {"condition_accuracy"} | {f"condition_accuracy_{c}" for c in train.condition_names}


def test_interrupted_training_resumes_to_the_same_model(tmp_path, monkeypatch):
    train = random_train_set(n_per_condition=8, n_conditions=2)
    cfg = {**TINY, "epochs": 2}
    straight = MDFL(cfg, seed=1)
    straight.fit(train)

    calls = {"n": 0}
    original = Trainer.epoch

    def crash_on_second_epoch(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    first = MDFL(cfg, seed=1)
    monkeypatch.setattr(Trainer, "epoch", crash_on_second_epoch)
    with pytest.raises(KeyboardInterrupt):
        first.fit(train, workdir=tmp_path)
    monkeypatch.setattr(Trainer, "epoch", original)
    assert (tmp_path / "partial.pt").is_file()
    resumed = MDFL(cfg, seed=1)
    resumed.fit(train, workdir=tmp_path)
    assert len(resumed.training_log) == 2
    np.testing.assert_array_equal(resumed.describe(train.frames[:4]), straight.describe(train.frames[:4]))


def test_diagnostics_never_change_the_training():
    """Per-epoch diagnostics run the nets in training mode; they restore what they move, so the
    weights are the same whether they run every epoch or only after the last."""
    train = random_train_set(n_per_condition=8, n_conditions=2)
    every = MDFL({**TINY, "epochs": 3, "diagnostics_every": 1}, seed=2)
    every.fit(train)
    last = MDFL({**TINY, "epochs": 3, "diagnostics_every": 5}, seed=2)
    last.fit(train)
    for (name, a), b in zip(every.net.state_dict().items(), last.net.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    assert "grad_image_enc" in every.training_log[0] and "grad_image_enc" not in last.training_log[0]
    assert "grad_image_enc" in last.training_log[-1]  # the last epoch always logs them


def test_training_on_builtin_data_lowers_loss_and_learns_conditions():
    """A short run on a slice of ``synthetic-seasons``: joint loss falls, condition accuracy > chance."""
    from vprbench.datasets import get_dataset

    ds = get_dataset("synthetic-seasons", train_frames=24, test_frames=12, width=128, height=80)
    ds.use_disk_cache = False
    train = ds.train_set((64, 64), "rgb")
    m = MDFL({**TINY, "epochs": 12, "lr": 1e-3}, seed=0)  # 4 × 24 frames: a faster rate than the default
    m.fit(train)
    log = m.training_log
    assert log[-1]["joint"] < log[0]["joint"]
    test = {c: ds.frames(c, "test", (64, 64), "rgb") for c in ds.conditions}
    acc = m.test_metrics(test)["condition_accuracy"]
    assert acc > 1.0 / len(ds.conditions) + 0.15, acc


def test_descriptor_choice_shares_the_checkpoint_but_not_the_descriptor_cache():
    from vprbench import create_method

    a, b = create_method("mdfl"), create_method("mdfl", {"descriptor": "z"})
    assert a.training_fingerprint() == b.training_fingerprint()
    assert a.fingerprint() != b.fingerprint()
    c = create_method("mdfl", {"w_gan": 0.0})
    assert c.training_fingerprint() != a.training_fingerprint()
