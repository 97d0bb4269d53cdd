"""Matchers learned on the training split (``seqnet``, ``seqnet-seqslam``): fitted once per unit in
its describe stage, on the unit's training descriptors of every condition
(:func:`~vprbench.engine.training_descriptors.training_descriptors`: the training frames only, never
the test split), and applied there to each condition's test descriptors, so the score calls get
plain ``(N, D')`` arrays (:attr:`~vprbench.scoring.registry.MatcherSpec.fit`).

Computed only for a run whose ``--matchers`` names such a matcher; a dataset without training
frames, or a fit that fails on the method's descriptors, gives that matcher an ``n/a`` row with
the reason (every other row is scored).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vprbench.errors import VprbenchError
from vprbench.stages import stage


def fit_sequence_matchers(specs: list[Any], configs: dict[str, Any], seed: int, method: Any, dataset: Any,
                          checkpoint_tag: str, descriptors: dict[str, np.ndarray | Path]
                          ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, str], dict[str, Any]]:
    """Fit every learned matcher of the run for one unit and describe its test conditions.

    Args:
        specs: the run's learned matchers (:func:`~vprbench.engine.config.learned_matchers`, not
            empty); configs: matcher → its typed config (:func:`~vprbench.engine.config.matcher_configs`).
        seed: the unit's seed (the run's ``seed`` for a method that has none).
        method: the unit's fitted method; dataset: its dataset; checkpoint_tag: the checkpoint's
            identity (keys the training descriptors as the test ones).
        descriptors: condition → the unit's ``(N, D)`` test descriptors (or their ``.npy`` file).

    Returns:
        ``(learned, skip, record)``: matcher → condition → ``(N, D')`` float32; matcher → why it
        has no descriptors; matcher → what its fit recorded (chosen epoch, per-epoch history).
    """
    from vprbench.engine.tasks import array_of
    from vprbench.engine.training_descriptors import training_descriptors

    try:
        with stage("describe"):
            train = training_descriptors(method, dataset, checkpoint_tag=checkpoint_tag)
    except VprbenchError as exc:
        return {}, {s.name: f"matcher {s.name!r} learns on training descriptors: {exc}" for s in specs}, {}
    X, labels, places = train.stacked()
    learned, skip, record = {}, {}, {}
    fits: dict[Any, Any] = {}  # one fit per distinct training (seqnet-seqslam reuses seqnet's)
    for spec in specs:
        config = configs[spec.name]
        key = (spec.fit, config.fit_key() if hasattr(config, "fit_key") else (spec.name, repr(config)))
        try:
            if key not in fits:
                with stage("fit"):
                    fits[key] = spec.fit(X, labels, places, config, int(seed))
            fitted = fits[key]
            learned[spec.name] = {c: np.asarray(fitted(array_of(d)), dtype=np.float32) for c, d in descriptors.items()}
        except VprbenchError as exc:
            skip[spec.name] = f"matcher {spec.name!r}: {exc}"
            continue
        record[spec.name] = {"training_frames": int(len(X)), "epoch": getattr(fitted, "epoch", None),
                             "history": getattr(fitted, "history", None)}
    return learned, skip, record

