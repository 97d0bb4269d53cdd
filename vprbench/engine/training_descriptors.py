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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vprbench.engine.describing import Described, cached_rows, descriptor_dir, entry_lock
from vprbench.plugins.method import Method


@dataclass
class TrainingDescriptors(Described):
    """Descriptors of the training frames of every training condition of one unit (a
    :class:`~vprbench.engine.describing.Described`: ``descriptors`` condition → ``(n_c, D)``
    float32, row ``i`` for training frame ``frames[c][i]``; ``files``, ``from_cache``, ``seconds``).

    Attributes:
        places: condition → ``(n_c,)`` int64 place index of each row (its frame index along the
            route for index-aligned traversals, the dataset's place for datasets with positions).
        frames: condition → ``(n_c,)`` int64 index of each row within the condition's training split.
    """

    places: dict[str, np.ndarray] = field(default_factory=dict)
    frames: dict[str, np.ndarray] = field(default_factory=dict)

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


def training_descriptors(method: Method, dataset, *, checkpoint_tag: str = "", max_frames: int | None = None
                         ) -> TrainingDescriptors:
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
    from vprbench.errors import DatasetError

    if not dataset.has_train():
        raise DatasetError(f"dataset {dataset.name!r} has no training frames; set test_frames/train_frames for it, "
                           "e.g. --set dataset.test_frames=1000")
    folder = training_folder(descriptor_dir(method, dataset, checkpoint_tag, raw=True), max_frames)
    conditions = dataset.train_conditions()
    aligned = all(dataset.positions(c) is None for c in conditions)
    idx = {c: dataset.indices(c, "train") for c in conditions}
    local = {c: sample_frames(len(idx[c]), max_frames) for c in conditions}

    def inputs(c: str):
        if method.reads_frames:
            return dataset.frames_at(c, "train", local[c], method.input_size, method.color)
        names = dataset.image_names(c, "train")
        return [names[i] for i in local[c]]

    with entry_lock(folder):
        out = cached_rows(method, folder, {c: len(local[c]) for c in conditions}, inputs)
    places = {c: None if aligned else dataset.train_places(c, idx[c][local[c]]) for c in conditions}
    return TrainingDescriptors(**vars(out), frames=local, places={
        c: np.asarray(idx[c][local[c]] if places[c] is None else places[c], dtype=np.int64) for c in conditions})
