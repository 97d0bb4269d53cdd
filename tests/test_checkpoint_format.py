"""One checkpoint format (issue 25 item 4): the checkpoint cache's file, a learned method's weights
and an epoch loop's partial checkpoint are one envelope (format, kind, method); the layouts written
before it still load, so no cached checkpoint is trained again."""
import io

import numpy as np
import pytest
import torch
from test_runner import make_route

from vprbench.engine.config import build_config
from vprbench.engine.fitting import checkpoint_path, ensure_fitted
from vprbench.engine.preflight import load_datasets, make_method
from vprbench.errors import MethodError
from vprbench.plugins.epoch_loop import EpochLoop
from vprbench.store.checkpoints import CHECKPOINT_FORMAT, load_checkpoint, open_envelope

TINY_MDFL = ["mdfl.epochs=1", "mdfl.batch_size=8", "mdfl.max_train_frames=16", "mdfl.diagnostics_every=1000"]


def setup(tmp_path, monkeypatch, overrides=()):
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    cfg = build_config(None, ["dataset.tolerance=1", "dataset.train_frames=12", "dataset.test_frames=18", *overrides], methods=["mdfl"],
                       datasets=[str(route)])
    (ds,) = load_datasets(cfg)
    return cfg, ds


def header(state):
    return {k: state[k] for k in ("format", "kind", "method")}


def test_the_three_checkpoints_are_one_envelope(tmp_path, monkeypatch):
    cfg, ds = setup(tmp_path, monkeypatch, TINY_MDFL)
    method = make_method("mdfl", cfg)
    fit = ensure_fitted(method, ds)
    cached = load_checkpoint(fit.checkpoint)
    assert header(cached) == {"format": CHECKPOINT_FORMAT, "kind": "fitted", "method": "mdfl"}
    assert header(cached["state"]) == {"format": CHECKPOINT_FORMAT, "kind": "weights", "method": "mdfl"}
    loop = EpochLoop("mdfl", modules={"m": torch.nn.Linear(2, 2)}, optimizers={}, epochs=1, seed=0,
                     checkpoint_dir=tmp_path / "partial", verbose=False)
    loop.run(lambda epoch, generator: {"loss": 0.0})
    assert header(load_checkpoint(tmp_path / "partial" / "partial.pt")) == {
        "format": CHECKPOINT_FORMAT, "kind": "partial", "method": "mdfl"}
    with pytest.raises(MethodError, match=r"method 'mdfl': not a mdfl checkpoint \(fitted\) of format 3 \(got weights"):
        open_envelope(cached["state"], "fitted", "mdfl", "delete it")


def test_a_checkpoint_written_before_the_envelope_loads_without_training(tmp_path, monkeypatch):
    cfg, ds = setup(tmp_path, monkeypatch, TINY_MDFL)
    first = make_method("mdfl", cfg)
    fit = ensure_fitted(first, ds)
    new = load_checkpoint(fit.checkpoint)
    weights = {k: v for k, v in new["state"].items() if k != "kind"}
    old = {"method": {**weights, "format": 2}, "name": "mdfl",  # the cache file as vprbench wrote it until now
           **{k: new[k] for k in ("fit_seconds", "config", "dataset", "seed", "provenance", "diagnostics")}}
    buffer = io.BytesIO()
    torch.save(old, buffer)
    checkpoint_path(first, ds).write_bytes(buffer.getvalue())
    again = make_method("mdfl", cfg)
    loaded = ensure_fitted(again, ds)
    assert loaded.from_cache and loaded.checkpoint == fit.checkpoint  # loaded, not trained again
    frames = ds.frames("a", "test", again.input_size, again.color)[:4]
    np.testing.assert_array_equal(again.describe(frames), first.describe(frames))


def test_a_partial_checkpoint_written_before_the_envelope_resumes(tmp_path):
    net = torch.nn.Linear(2, 2)
    old = {"fingerprint": "f", "epochs_done": 1, "modules": {"m": net.state_dict()}, "optimizers": {},
           "log": [{"epoch": 1, "loss": 0.5, "seconds": 2.0}]}
    (tmp_path / "w").mkdir()
    torch.save(old, tmp_path / "w" / "partial.pt")
    loop = EpochLoop("toy", modules={"m": torch.nn.Linear(2, 2)}, optimizers={}, epochs=2, seed=0,
                     checkpoint_dir=tmp_path / "w", fingerprint="f", verbose=False)
    epochs = []
    log = loop.run(lambda epoch, generator: epochs.append(epoch) or {"loss": 0.1})
    assert epochs == [1] and log[0]["loss"] == 0.5 and loop.resumed_seconds == 2.0
