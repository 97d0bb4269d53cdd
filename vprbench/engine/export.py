"""``vprbench export RUN``: a finished run's descriptors and top-K predictions as files anyone can open.

For every dataset × method the run scored (``methods.csv`` status ``ok``) it writes

* ``descriptors/<dataset>/<method>.h5``: every condition's test descriptors with their image
  names, in the matrix layout of :mod:`vprbench.store.descriptor_files` (``names``, ``descriptors``;
  attributes ``metric``, ``method``, ``dataset``, ``run_id`` and the fingerprints), which the
  ``precomputed`` method reads back;
* ``predictions/<dataset>/<method>/<ref>__<query>.csv``: per query of each condition pair of the
  run, its ``top_k`` nearest references by the method's distance (single-image ranking), columns
  ``query, rank, reference, distance, correct`` (``correct``: the reference is a true match).

Descriptors come from the descriptor cache through the code path the run used
(:func:`vprbench.engine.condition_stage.scored_descriptors`, after :func:`vprbench.engine.fitting.ensure_fitted`: with
the condition removed where the method asks for it), so
where the cache was cleared they are computed again, the same bytes. The export refuses a run
whose inputs (dataset content, method config or code, torch runtime) have changed since: those
descriptors would not be the run's.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.engine.config import RunConfig, apply_mapping
from vprbench.errors import RunFolderError
from vprbench.store.run_format import safe_name
from vprbench.store.atomic import atomic_write_text

#: Columns of an exported top-N ranking, one row per (query, rank) — not a run folder's predictions files
#: (:data:`vprbench.store.run_format.PREDICTION_COLUMNS`: one best match per query and matcher).
RANKING_COLUMNS = ["query", "rank", "reference", "distance", "correct"]


@dataclass
class ExportSummary:
    """What :func:`export_run` wrote: the folder, one HDF5 file per dataset × method, the CSVs."""

    folder: Path
    descriptor_files: list[Path] = field(default_factory=list)
    prediction_files: list[Path] = field(default_factory=list)
    recomputed: list[str] = field(default_factory=list)  # dataset/method whose descriptors were not cached


def descriptor_path(out: Path, dataset: str, method: str) -> Path:
    return Path(out) / "descriptors" / safe_name(dataset) / f"{safe_name(method)}.h5"


def prediction_path(out: Path, dataset: str, method: str, ref: str, query: str) -> Path:
    return Path(out) / "predictions" / safe_name(dataset) / safe_name(method) / f"{safe_name(ref)}__{safe_name(query)}.csv"


def config_from_record(config: dict[str, Any]) -> RunConfig:
    """The :class:`RunConfig` a run recorded in ``run.json`` (``config``), checked like a TOML file."""
    mapping = {k: v for k, v in config.items() if k not in ("method_config", "dataset_config") and v is not None}
    mapping["method"] = config.get("method_config") or {}
    mapping["dataset"] = config.get("dataset_config") or {}
    cfg = RunConfig()
    apply_mapping(cfg, mapping, "run.json config")
    return cfg


def export_run(run: str | Path, out: str | Path | None = None, *, top_k: int = 10) -> ExportSummary:
    """Export a finished run (module docstring) into ``out`` (default ``RUN/export``).

    Raises:
        RunFolderError: the run is missing, not complete, or its inputs changed since it ran.
    """
    from vprbench.store.descriptor_files import write_descriptors
    from vprbench.engine.condition_stage import scored_descriptors
    from vprbench.engine.fitting import ensure_fitted
    from vprbench.engine.preflight import make_method, prepare
    from vprbench.progress import say
    from vprbench.store.run_reader import load_run
    from vprbench.store.run_format import method_folder, method_key
    from vprbench.plugins.containment import kept_process_state
    from vprbench.store.cache import anchor_cache_root

    if top_k < 1:
        raise RunFolderError(f"--top-k {top_k}: give at least 1 prediction per query")
    loaded = load_run(run)
    record = loaded.record
    cfg = config_from_record(record.get("config") or {})
    folder = Path(os.path.abspath(Path(out) if out is not None else loaded.path / "export"))  # before any plugin code
    anchor_cache_root()
    datasets = prepare(cfg).datasets
    summary = ExportSummary(folder)
    ok = loaded.methods[loaded.methods["status"] == "ok"]
    for ds in datasets:
        pairs = [tuple(p) for p in (record.get("datasets") or {}).get(ds.name, {}).get("pairs") or
                 ds.condition_pairs(cfg.ordered_pairs)]
        rows = ok.loc[ok["dataset"] == ds.name]
        for name, seed in zip(rows["method"], rows["seed"].fillna("").astype(str)):
            key = method_key(ds.name, name, seed)
            method = make_method(name, cfg, int(seed) if seed else None)
            name = method_folder(name, seed)  # one file per trained model: <method>@seed<k>
            now = _unchanged_inputs(loaded.path, key, (record.get("inputs") or {}).get(key), ds, method)
            with kept_process_state(f"method {name!r} (export)"):  # a chdir of its code ends with it
                method.prepare()
                fit = ensure_fitted(method, ds)
                described, _ = scored_descriptors(method, ds, checkpoint_tag=fit.identity[:8], seed=int(seed) if seed else 0)
            if len(described.from_cache) < len(ds.conditions):
                summary.recomputed.append(key)
            names = [n for c in ds.conditions for n in ds.image_names(c, "test")]
            matrix = np.concatenate([described.descriptors[c] for c in ds.conditions])
            attrs = {"layout": "vprbench-matrix-1", "metric": method.metric, "method": name,
                     "method_label": method.label, "dataset": ds.name, "run_id": loaded.run_id,
                     "conditions": json.dumps(list(ds.conditions)), "inputs": json.dumps(now, sort_keys=True)}
            path = write_descriptors(descriptor_path(folder, ds.name, name), names, matrix, attrs)
            summary.descriptor_files.append(path)
            for ref, query in pairs:
                p = prediction_path(folder, ds.name, name, ref, query)
                atomic_write_text(p, _top_k(ds, ref, query, described.descriptors, method.metric, top_k))
                summary.prediction_files.append(p)
            say(f"[{ds.name}] {name}: {len(names)} descriptors → {path}"
                + (" (recomputed: not in the cache)" if key in summary.recomputed else ""))
    return summary


def _unchanged_inputs(run: Path, key: str, stored: dict[str, Any] | None, ds: Any, method: Any) -> dict[str, Any]:
    """The inputs of ``key`` now (dataset, method, runtime fingerprints), after checking them
    against those the run recorded (``stored``).

    Raises:
        RunFolderError: one changed since the run, so its descriptors would not be the run's.
    """
    from vprbench.engine.resume import cell_inputs
    from vprbench.store.cache import fingerprint

    now = cell_inputs(ds, method)
    if stored is not None and fingerprint(stored) != fingerprint(now):
        what = [part for part in ("dataset", "method", "runtime") if stored.get(part) != now.get(part)]
        raise RunFolderError(
            f"run {run}: the {' and '.join(what)} of {key} changed since the run (its "
            f"{', '.join(what)} fingerprint differs), so its descriptors cannot be exported as the run's; "
            "run `vprbench run` again with this code and data and export that run")
    return now


def _top_k(ds: Any, ref: str, query: str, descriptors: dict[str, np.ndarray], metric: str, top_k: int) -> str:
    """The ``predictions/…csv`` text of one pair: per query its ``top_k`` nearest references by
    ``metric`` (single-image ranking), columns :data:`RANKING_COLUMNS`."""
    from vprbench.scoring.knn import nearest

    r, q = descriptors[ref], descriptors[query]
    idx, dist = nearest(r, q, metric, top_k, backend="dense")
    gt = ds.ground_truth(ref, query)
    correct = np.stack([np.isin(idx[i], gt.matches[i]) for i in range(len(q))]) if len(q) else idx > 0
    ref_names, query_names = np.array(ds.image_names(ref, "test")), ds.image_names(query, "test")
    frame = pd.DataFrame({
        "query": np.repeat(query_names, idx.shape[1]),
        "rank": np.tile(np.arange(1, idx.shape[1] + 1), len(q)),
        "reference": ref_names[idx.ravel()],
        "distance": dist.ravel().astype(np.float64),
        "correct": correct.ravel(),
    }, columns=RANKING_COLUMNS)
    return frame.to_csv(index=False, float_format="%.9g")
