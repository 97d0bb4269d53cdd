"""How much of the condition each method's descriptors carry, measured in every run on training
frames only (:mod:`vprbench.plugins.condition`), removing it (``remove_condition = inlp``, applied
by the engine to any method's descriptors), and what ``run.json`` records of both.

The probe reads :data:`PROBE_FRAMES` evenly spaced training places of every training condition
(the training-split descriptor stage, :func:`~vprbench.engine.training_descriptors.training_descriptors`,
cached beside the test descriptors) — a few hundred frames, well under a second per method —
and scores a fresh linear classifier on place blocks it never saw. Where no probe can be made
(no training split, one condition), the record says why instead of a number.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from vprbench.engine.describing import Described, descriptor_dir, entry_lock
from vprbench.engine.training_descriptors import training_descriptors
from vprbench.plugins.condition import NullspaceProjection, condition_probe
from vprbench.plugins.method import Method
from vprbench.stages import stage
from vprbench.store.atomic import atomic_write
from vprbench.store.cache import cache_writable, load_array, save_array
from vprbench.store.path_names import cache_component

#: Training frames per condition the probe reads (evenly spaced places along the route).
PROBE_FRAMES = 100


def probe_record(method: Method, dataset, *, checkpoint_tag: str = "", seed: int = 0,
                 transform: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, Any]:
    """``run.json``'s ``diagnostics`` fields of the condition probe of one unit.

    ``{"condition_probe": accuracy, "condition_probe_chance": chance, "condition_probe_frames": N}``
    (accuracy and chance in [0, 1], ``N`` training frames over all conditions), or
    ``{"condition_probe": None, "condition_probe_chance": None, "condition_probe_reason": why}``.
    ``transform``: ``(N, D) -> (N, D)`` applied to the training descriptors first (the
    ``remove_condition`` projection the method is scored with).
    """
    def none(why: str) -> dict[str, Any]:
        return {"condition_probe": None, "condition_probe_chance": None, "condition_probe_reason": why}

    if not dataset.has_train():
        return none(f"dataset {dataset.name!r} has no training frames")
    conditions = dataset.train_conditions()
    if len(conditions) < 2:
        return none(f"dataset {dataset.name!r} has one training condition ({', '.join(conditions)}): "
                    "there is no condition to read")
    with stage("condition"):
        try:
            train = training_descriptors(method, dataset, checkpoint_tag=checkpoint_tag, max_frames=PROBE_FRAMES)
        except Exception as exc:  # noqa: BLE001 - a method that cannot describe training frames still scores
            return none(f"its training frames could not be described: {type(exc).__name__}: {exc}")
        X, labels, places = train.stacked()
        if transform is not None:
            X = transform(X)
        accuracy, chance = condition_probe(X, labels, places, seed=seed)
    if not np.isfinite(accuracy):
        return none(f"{len(X)} training frames in too few place blocks for a grouped probe")
    return {"condition_probe": round(float(accuracy), 4), "condition_probe_chance": round(float(chance), 4),
            "condition_probe_frames": int(len(X))}


def scored_descriptors(method: Method, dataset, *, checkpoint_tag: str = "", seed: int = 0) -> tuple[Described, "Removal | None"]:
    """The test descriptors a unit is scored with: the method's own
    (:func:`~vprbench.engine.describing.describe_dataset`), with the condition removed where the
    method's ``remove_condition`` says so (then also the :class:`Removal`)."""
    from vprbench.engine.describing import describe_dataset

    raw = describe_dataset(method, dataset, checkpoint_tag=checkpoint_tag)
    if method.remove_condition == "none":
        return raw, None
    removal = remove_condition(method, dataset, raw, checkpoint_tag=checkpoint_tag, seed=seed)
    return removal.described, removal


#: Files of a fitted projection, in the ``inlp/`` folder beside the projected test descriptors.
PROJECTION_ARRAYS = ("basis", "mean", "scale", "span")  # float64: a projection read back transforms to the same bytes
PROJECTION_RECORD = "record.json"


@dataclass
class Removal:
    """The condition removed from one unit's test descriptors (``remove_condition = inlp``).

    Attributes:
        described: the projected test descriptors (condition → ``(N, D)`` float32) and their
            files, with the raw ``describe`` timing.
        record: ``run.json`` ``diagnostics.inlp``: rank removed, iterations, the held-out grouped
            probe before each removal and after the last (``probe_after``, ``at_chance``: on place
            blocks the fit never saw), its chance level, the held-out blocks, frames fitted / held
            out, training frames and fit seconds (:meth:`NullspaceProjection.record`).
        transform: ``(n, D) -> (n, D)``, the projection (for the probe after removal).
    """

    described: Described
    record: dict[str, Any]
    transform: Callable[[np.ndarray], np.ndarray]


def remove_condition(method: Method, dataset, raw: Described, *, checkpoint_tag: str = "", seed: int = 0) -> Removal:
    """``raw`` (the method's own test descriptors) with the condition removed by INLP
    (:class:`~vprbench.plugins.condition.NullspaceProjection`) cross-fitted on the method's
    descriptors of every training frame (:func:`training_descriptors`): two thirds of the place
    blocks fitted, the rest held out for its stopping rule; never a test frame.

    Cache: the folder of the unit's descriptors *with* ``remove_condition`` in its fingerprint
    (:func:`~vprbench.engine.describing.descriptor_dir`; never a ``none`` entry) holds the
    projected ``<condition>.npy`` and ``inlp/`` (the projection's ``basis``, ``mean``, ``scale``,
    ``span`` and ``record.json``): a complete projection is read, not fitted again.

    Raises:
        DatasetError: the dataset has no training frames (the preflight refuses that first).
    """
    folder = descriptor_dir(method, dataset, checkpoint_tag)
    with entry_lock(folder):
        return _remove(method, dataset, raw, folder, checkpoint_tag, seed)


def _remove(method: Method, dataset, raw: Described, folder: Path, checkpoint_tag: str, seed: int) -> Removal:
    projection, record = _load_projection(folder / "inlp")
    fresh = projection is None
    if fresh:
        with stage("condition"):
            train = training_descriptors(method, dataset, checkpoint_tag=checkpoint_tag)
            X, labels, places = train.stacked()
            t0 = time.perf_counter()
            projection = NullspaceProjection(seed=seed).fit(X, labels, places)
            record = {**projection.record(), "frames": int(len(X)), "fit_seconds": round(time.perf_counter() - t0, 3)}
            _save_projection(folder / "inlp", projection, record)
    out: dict[str, np.ndarray] = {}
    files: dict[str, Path] = {}
    with stage("condition"):
        for c, desc in raw.descriptors.items():
            path = folder / f"{cache_component(c)}.npy"
            entry = None if fresh else load_array(path, rows=len(desc), shape=(None, desc.shape[1]), dtype=np.float32,
                                                  finite=True)
            out[c] = projection.transform(desc) if entry is None else entry
            if entry is not None or save_array(path, out[c]):
                files[c] = path
    described = Described(out, raw.seconds, raw.timed_frames, raw.n_frames, list(raw.from_cache), files)
    return Removal(described, record, projection.transform)


def _save_projection(folder: Path, projection: NullspaceProjection, record: dict[str, Any]) -> None:
    if not cache_writable():
        return
    for name in PROJECTION_ARRAYS:
        save_array(folder / f"{name}.npy", np.asarray(getattr(projection, name), dtype=np.float64))
    with atomic_write(folder / PROJECTION_RECORD, "w") as fh:  # written last: the projection is complete
        fh.write(json.dumps(record, sort_keys=True))


def _load_projection(folder: Path) -> tuple[NullspaceProjection | None, dict[str, Any]]:
    """The projection saved in ``folder`` and its record, or ``(None, {})`` (absent or damaged:
    fitted again)."""
    try:
        record = json.loads((folder / PROJECTION_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, {}
    mean = load_array(folder / "mean.npy", shape=(None,), dtype=np.float64, finite=True)
    if not isinstance(record, dict) or mean is None:
        return None, {}
    scale = load_array(folder / "scale.npy", shape=(len(mean),), dtype=np.float64, finite=True)
    basis = load_array(folder / "basis.npy", shape=(None, len(mean)), dtype=np.float64, finite=True)
    # the span kept (fitted frames × D: 184 MB for EfficientNet-Lite0 on Nordland dev); a float32 copy
    # made the probe after removal of a cached projection differ from the fresh fit's
    span = load_array(folder / "span.npy", shape=(None, len(mean)), dtype=np.float64, finite=True)
    if scale is None or basis is None or span is None:
        return None, {}
    return NullspaceProjection(basis=basis, mean=mean, scale=scale, span=span), record
