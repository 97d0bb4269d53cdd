"""Train learned methods once and cache their checkpoints.

Checkpoint path: ``<cache>/checkpoints/<dataset>-<dataset fp>/<method>-<method fp>.pt``, so a
changed config, seed or training set trains anew and an unchanged one is reused. Per-epoch
partial checkpoints (for resuming an interrupted training) live beside it in a folder of the
same name.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch


from .cache import cache_root
from .method import Method


@dataclass
class FitOutcome:
    checkpoint: Path | None
    fit_seconds: float | None  # None: the method has nothing to fit
    from_cache: bool


def checkpoint_path(method: Method, dataset) -> Path:
    return cache_root() / "checkpoints" / f"{dataset.name}-{dataset.fingerprint()}" / f"{method.name}-{method.training_fingerprint()}.pt"


def ensure_fitted(method: Method, dataset, *, force: bool = False) -> FitOutcome:
    """Load the cached checkpoint of ``method`` on ``dataset``, or fit and store it.

    Methods that learn nothing still get ``fit`` called (a no-op by default) and no checkpoint.
    """
    if not method.learned:
        # Not checkpointed; a plugin may still override fit() (e.g. a PCA projection) without
        # declaring itself learned, so call it when there is something to fit on.
        if type(method).fit is Method.fit or not dataset.has_train():
            return FitOutcome(None, None, False)
        t0 = time.perf_counter()
        method.fit(dataset.train_set(method.input_size, method.color))
        return FitOutcome(None, time.perf_counter() - t0, False)
    path = checkpoint_path(method, dataset)
    if path.is_file() and not force:
        state = torch.load(path, map_location="cpu", weights_only=False)
        method.load_state_dict(state["method"])
        return FitOutcome(path, float(state.get("fit_seconds", 0.0)), True)
    method.checkpoint_dir = path.with_suffix("")
    train = dataset.train_set(method.input_size, method.color)
    t0 = time.perf_counter()
    method.fit(train)
    seconds = time.perf_counter() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    torch.save({"method": method.state_dict(), "fit_seconds": seconds, "name": method.name,
                "config": method.config_dict(), "dataset": dataset.name, "seed": method.seed}, tmp)
    os.replace(tmp, path)
    partial = method.checkpoint_dir / "partial.pt"
    if partial.is_file():
        partial.unlink()
    return FitOutcome(path, seconds, False)
