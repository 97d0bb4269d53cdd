"""The training-split descriptor stage: a unit's descriptors of the *training* frames of every
condition, as files beside its test descriptors (never the test split).

Computed only where something needs them — the condition probe of every method, ``remove_condition
= inlp``, a matcher that learns from training descriptors — with the fitted method of the unit,
so they come from the same weights as its test descriptors.

Cache: the unit's descriptor folder (:func:`~vprbench.engine.describing.descriptor_dir`, keyed like
the test descriptors: dataset and method fingerprints, checkpoint, device; the method's own
descriptors, before any ``remove_condition``) holds
``train/<condition>.npy`` (every training frame) or ``train-sample<n>/<condition>.npy`` (``n``
evenly spaced training places per condition). A complete file (one finite row per frame) is the
stage's output and is read, not recomputed; anything else is described again and written with
the cache's atomic writer (docs/architecture.md invariant 1).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vprbench.plugins.method import Method, check_descriptors
from vprbench.store.atomic import locked
from vprbench.store.cache import cache_writable, load_array, save_array
from vprbench.store.path_names import cache_component


@dataclass
class TrainingDescriptors:
    """Descriptors of the training frames of every training condition of one unit.

    Attributes:
        descriptors: condition → ``(n_c, D)`` float32, row ``i`` for training frame ``frames[c][i]``.
        places: condition → ``(n_c,)`` int64 place index of each row (its frame index along the
            route for index-aligned traversals, the dataset's place for datasets with positions).
        frames: condition → ``(n_c,)`` int64 index of each row within the condition's training split.
        files: condition → its ``.npy`` in the cache (read or written now; none without a cache).
        from_cache: conditions read from the cache.
        seconds: wall time of the ``describe`` calls made now (0 where everything was cached).
    """

    descriptors: dict[str, np.ndarray]
    places: dict[str, np.ndarray]
    frames: dict[str, np.ndarray]
    files: dict[str, Path] = field(default_factory=dict)
    from_cache: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X (N, D) float32, condition label (N,) int64 indexing the conditions in order, place (N,) int64)``."""
        names = list(self.descriptors)
        X = np.concatenate([self.descriptors[c] for c in names])
        labels = np.concatenate([np.full(len(self.descriptors[c]), k, dtype=np.int64) for k, c in enumerate(names)])
        return X, labels, np.concatenate([self.places[c] for c in names])


def sample_frames(n_train: int, max_frames: int | None) -> np.ndarray:
    """``(n,)`` indices within a training split of ``n_train`` frames: all, or ``max_frames``
    evenly spaced ones (first and last included)."""
    if max_frames is None or n_train <= max_frames:
        return np.arange(n_train, dtype=np.int64)
    return np.unique(np.linspace(0, n_train - 1, int(max_frames)).round().astype(np.int64))


def training_folder(test_folder: Path, max_frames: int | None) -> Path:
    """Where a unit's training descriptors live, beside its test descriptors in ``test_folder``."""
    return test_folder / ("train" if max_frames is None else f"train-sample{int(max_frames)}")


def training_descriptors(method: Method, dataset, *, checkpoint_tag: str = "", max_frames: int | None = None,
                         use_cache: bool = True) -> TrainingDescriptors:
    """Descriptors of every training condition's training frames with the fitted ``method``.

    Args:
        method: the unit's method, fitted (the same object its test frames were described with).
        dataset: the unit's dataset; it must have a training split (:meth:`Dataset.has_train`).
        checkpoint_tag: the checkpoint's identity, as for the test descriptors.
        max_frames: at most this many evenly spaced training frames per condition (the same
            places in every condition of an aligned dataset); ``None``: every training frame.

    Returns:
        condition → ``(n_train, D)`` float32 in :attr:`TrainingDescriptors.descriptors` (with the
        rows' places and frame indices): the method's own descriptors, before any condition is
        removed from them. The test split is never read.

    Raises:
        DatasetError: the dataset has no training frames.
        MethodError: the method's descriptors are not ``(n, D)`` finite values.
    """
    from vprbench.engine.describing import descriptor_dir
    from vprbench.errors import DatasetError

    if not dataset.has_train():
        raise DatasetError(f"dataset {dataset.name!r} has no training frames; set test_frames/train_frames for it, "
                           "e.g. --set dataset.test_frames=1000")
    folder = training_folder(descriptor_dir(method, dataset, checkpoint_tag, raw=True), max_frames)
    if use_cache and cache_writable():
        with locked(folder):
            return _describe(method, dataset, folder, max_frames, use_cache)
    return _describe(method, dataset, folder, max_frames, use_cache)


def _describe(method: Method, dataset, folder: Path, max_frames: int | None, use_cache: bool) -> TrainingDescriptors:
    conditions = dataset.train_conditions()
    aligned = all(dataset.positions(c) is None for c in conditions)
    out = TrainingDescriptors({}, {}, {})
    for c in conditions:
        idx = dataset.indices(c, "train")
        local = sample_frames(len(idx), max_frames)
        places = dataset.train_places(c, idx[local]) if not aligned else None
        out.frames[c] = local
        out.places[c] = np.asarray(idx[local] if places is None else places, dtype=np.int64)
        path = folder / f"{cache_component(c)}.npy"
        entry = load_array(path, rows=len(local), dtype=np.float32, finite=True) if use_cache else None
        if entry is not None and entry.ndim == 2 and entry.shape[1] > 0:
            out.descriptors[c] = entry
            out.from_cache.append(c)
            out.files[c] = path
            continue
        t0 = time.perf_counter()
        if method.reads_frames:
            frames = dataset.frames_at(c, "train", local, method.input_size, method.color)
            desc = method.describe(frames)
        else:
            names = dataset.image_names(c, "train")
            desc = method.describe_images([names[i] for i in local])
        out.seconds += time.perf_counter() - t0
        out.descriptors[c] = check_descriptors(desc, len(local), method.name)
        if use_cache and save_array(path, out.descriptors[c]):
            out.files[c] = path
    return out
