"""The runner: the one place that knows the whole order of a benchmark run.

dataset → (fit) → describe → distances → matchers → metrics → run folder, for every dataset ×
method × condition pair, resumable cell by cell (see ``docs/results-format.md``).
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .cache import fingerprint
from .config import RunConfig
from .descriptors import degenerate_warnings, describe_dataset
from .distances import pairwise_distances
from .errors import MethodError, MethodUnavailable, VprbenchError
from .evaluate import TILED_CELLS, evaluate_cell, evaluate_cell_from_descriptors
from .fitting import ensure_fitted
from .pairs import pair_labels
from .preflight import dataset_notes, describe_conditions, load_datasets, make_method, method_label, prepare_run
from .progress import logging_to, progress, say
from .provenance import git_commit, machine, source_info, versions
from .registry import method_source
from .results import RunFolder
from .resume import cell_inputs, inputs_fingerprint, open_run_folder
from .run_format import ERRORS_LOG, RUN_LOG, method_key
from .storage import OutputError

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset


@dataclass
class RunSummary:
    path: Path
    failed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    resumed: bool = False


def run(cfg: RunConfig, out_dir: Path, *, run_id: str | None = None, resume: bool = True, command: str = "") -> RunSummary:
    """Run the benchmark described by ``cfg`` into ``out_dir/<run-id>``.

    A partial run with the same config is resumed unless ``resume`` is false or ``run_id`` names
    another folder. Errors in the configuration, datasets or method names are raised before any
    work starts; a method that fails or is unavailable is recorded and the others go on.
    """
    names, datasets = prepare_run(cfg)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)

    config_dict = cfg.to_dict()
    config_dict["methods"] = names
    config_fp = fingerprint(config_dict)
    plan = seed_plan(names, cfg)
    inputs = {method_key(ds.name, n, s): cell_inputs(ds, make_method(n, cfg, s or None)) for ds in datasets
              for n, s in plan}
    folder, resumed = open_run_folder(Path(out_dir), run_id, resume, config_dict, inputs)
    path = folder.path
    record = folder.read_record() if resumed else {}
    record.update({
        "run_id": folder.run_id,
        "created": record.get("created") or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "status": "partial",
        "command": command,
        "config": config_dict,
        "config_fingerprint": config_fp,
        "seed": cfg.seed,
        "seeds": cfg.run_seeds(),
        "threads": torch.get_num_threads(),
        "datasets": {d.name: {**d.info(), "pairs": [list(p) for p in d.condition_pairs(cfg.ordered_pairs)]}
                     for d in datasets},
        "inputs": inputs,
        "methods": record.get("methods", {}),
        "versions": versions(),
        "git_commit": git_commit(),
        "source": source_info(),
        "machine": machine(),
        "timings": record.get("timings", {}),
    })
    folder.write_record(record)
    summary = RunSummary(path, resumed=resumed)
    with logging_to(path / RUN_LOG):
        say(f"run {folder.run_id}: {command or 'vprbench run'}")
        if resumed:
            say(f"resuming run {folder.run_id} ({len(folder.done_cells())} cells already done)")
        clock = time.perf_counter()

        def write_record() -> None:  # total_seconds adds up every segment of a resumed run
            nonlocal clock
            now = time.perf_counter()
            record["timings"]["total_seconds"] = record["timings"].get("total_seconds", 0.0) + now - clock
            clock = now
            folder.write_record(record)

        for ds in datasets:
            shown: set[str] = set()
            for line in describe_conditions(ds, cfg) + dataset_notes(ds, shown):
                say(line)
            for name, seed in plan:
                try:
                    _run_method(name, ds, cfg, folder, record, summary, inputs[method_key(ds.name, name, seed)], seed)
                finally:
                    write_record()
                for line in dataset_notes(ds, shown):  # e.g. mixed image sizes, seen when frames load
                    say(line)
        record["status"] = "complete"
        record["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        write_record()
    return summary


def seed_plan(names: list[str], cfg: RunConfig) -> list[tuple[str, str]]:
    """``(method, seed)`` in run order: a learned method once per seed of ``cfg.run_seeds()``,
    a method that learns nothing once with seed ``""`` (its descriptors do not depend on it)."""
    plan = []
    for name in names:
        learned = make_method(name, cfg).learned
        plan += [(name, str(s)) for s in cfg.run_seeds()] if learned else [(name, "")]
    return plan


def _run_method(name: str, ds: "Dataset", cfg: RunConfig, folder: RunFolder, record: dict[str, Any],
                summary: RunSummary, inputs: dict[str, Any], seed: str = "") -> None:
    key = method_key(ds.name, name, seed)
    pairs = ds.condition_pairs(cfg.ordered_pairs)
    done = folder.done_cells()
    prior = folder.method_row(ds.name, name, seed)
    if prior and prior.get("status") == "ok" and all((ds.name, name, seed, r, q) in done for r, q in pairs):
        return
    method = make_method(name, cfg, int(seed) if seed else None)
    label = method_label(name, method)
    base = {"dataset": ds.name, "method": name, "method_label": label, "seed": seed, "learned": method.learned}
    tag = f"{name} (seed {seed})" if seed and len(cfg.run_seeds()) > 1 else name
    record["methods"][key] = {"status": "running", "reason": None, "label": label, "learned": method.learned,
                              "config": method.config_dict(), "fingerprint": method.fingerprint(),
                              "metric": method.metric, "source": method_source(name)}
    try:
        if method.learned and not ds.has_train():
            raise MethodUnavailable(f"dataset {ds.name!r} has no training frames for the learned method {name!r}")
        method.prepare()  # e.g. missing weights: skip before rendering or decoding any frame
        fit = ensure_fitted(method, ds)
        if fit.checkpoint is not None:
            say(f"[{ds.name}] {tag}: {'loaded' if fit.from_cache else 'trained'} checkpoint {fit.checkpoint}")
        if fit.provenance:
            record["methods"][key]["checkpoint"] = {"path": str(fit.checkpoint) if fit.checkpoint else None,
                                                    "from_cache": fit.from_cache, **fit.provenance}
        folder.write_training_log(ds.name, name, fit.log, seed)
        folder.write_diagnostics(ds.name, name, fit.diagnostics, seed)
        if fit.diagnostics:  # what the validation slice of the training frames said (no test frame used)
            record["methods"][key]["diagnostics"] = {k: v for k, v in fit.diagnostics.items() if not k.endswith("_image")}
        described = describe_dataset(method, ds, checkpoint_tag=fit.identity[:8])
        warnings = degenerate_warnings(described.descriptors, method.metric)
        for w in warnings:
            say(f"[{ds.name}] {tag}: WARNING — {w}")
        extra = method.test_metrics({c: ds.frames(c, "test", method.input_size, method.color) for c in ds.conditions}
                                    ) if method.reads_frames else {}
        any_desc = next(iter(described.descriptors.values()))
        timing = {"ms_per_image": described.ms_per_image, "timed_frames": described.timed_frames,
                  "device": str(method.device), "threads": torch.get_num_threads(),
                  "batch_size": getattr(method, "batch_size", None)}
        folder.set_method_row({**base, "status": "ok", "reason": "", **timing,
                               "fit_seconds": fit.fit_seconds, "bytes_per_descriptor": any_desc.shape[1] * any_desc.itemsize,
                               "descriptor_dim": any_desc.shape[1], "descriptor_dtype": str(any_desc.dtype),
                               "n_described": described.n_frames, "extra": extra, "warnings": "; ".join(warnings)})
        record["methods"][key]["warnings"] = warnings
        record["timings"][key] = {"fit_seconds": fit.fit_seconds, "fit_from_cache": fit.from_cache,
                                  "describe_seconds": described.seconds,
                                  "descriptors_from_cache": described.from_cache, **timing}
        labels = pair_labels(ds.conditions, pairs)
        seq_aucs = []
        match_seconds, matched_queries = 0.0, 0  # distances + both matchers + metrics, per query
        for ref, query in progress(pairs, desc=f"{ds.name} · {name}", unit="pair", leave=False):
            if (ds.name, name, seed, ref, query) in done:
                continue
            r, q = described.descriptors[ref], described.descriptors[query]
            gt, predictions, skip = ds.ground_truth(ref, query), {}, ds.unavailable_matchers()
            t0 = time.perf_counter()
            if len(r) * len(q) > TILED_CELLS:  # full routes: tiles from the descriptors, bounded memory
                rows, curves = evaluate_cell_from_descriptors(r, q, method.metric, gt, cfg.matcher,
                                                              cfg.single_confidence, cfg.metrics.recall_at,
                                                              skip=skip, predictions=predictions)
            else:
                D = pairwise_distances(r, q, method.metric)
                if not np.isfinite(D).all():
                    raise MethodError(f"method {name!r}: the {method.metric} distances between {ref!r} and {query!r} "
                                      f"have {int((~np.isfinite(D)).sum())} NaN/inf values; check its descriptors")
                rows, curves = evaluate_cell(D, gt, cfg.matcher, cfg.single_confidence, cfg.metrics.recall_at,
                                             skip=skip, predictions=predictions)
            match_seconds, matched_queries = match_seconds + time.perf_counter() - t0, matched_queries + len(q)
            cell = {**base, "ref_condition": ref, "query_condition": query, "pair": labels[(ref, query)],
                    "inputs_fingerprint": inputs_fingerprint(inputs)}
            folder.write_predictions(ds.name, name, ref, query, predictions, gt, seed)  # before the cell counts as done
            folder.add_cell([{**cell, "matcher": m, **vals} for m, vals in rows.items()], curves, ds.name, name, ref, query,
                            seed)
            for m, vals in rows.items():
                if vals["status"] != "ok":
                    say(f"[{ds.name}] {tag} {labels[(ref, query)]} {m}: n/a — {vals['reason']}")
            seq_aucs.append(rows["seqslam"]["auc"])
        if matched_queries:  # cells computed in this segment of the run (a resumed run: the new ones)
            row = {**folder.method_row(ds.name, name, seed), "match_ms_per_query": 1000.0 * match_seconds / matched_queries}
            folder.set_method_row(row)
            record["timings"][key]["match_ms_per_query"] = row["match_ms_per_query"]
        record["methods"][key]["status"] = "ok"
        finite = [a for a in seq_aucs if np.isfinite(a)]
        mean = f"mean sequence AUC {np.mean(finite):.3f} over {len(finite)} pairs, " if finite else ""
        cached = " (descriptors from cache; describe timed on a sample)" if described.from_cache and \
            len(described.from_cache) == len(ds.conditions) else ""
        say(f"[{ds.name}] {label}{f' (seed {seed})' if tag != name else ''}: {mean}{described.ms_per_image:.2f} ms/image{cached}")
    except MethodUnavailable as exc:
        _record_problem(folder, record, base, key, "skipped", str(exc))
        summary.skipped.append(f"{key}: {exc}")
        say(f"[{ds.name}] {tag}: skipped — {exc}")
    except (KeyboardInterrupt, SystemExit, OutputError):
        raise  # an output that cannot be written stops the run (finished cells are kept)
    except Exception as exc:  # noqa: BLE001 - one method's failure must not lose the others' work
        reason = str(exc) if isinstance(exc, VprbenchError) else f"{type(exc).__name__}: {exc}"
        _record_problem(folder, record, base, key, "failed", reason)
        if not isinstance(exc, VprbenchError):
            with open(folder.path / ERRORS_LOG, "a") as fh:
                fh.write(f"--- {key}\n{traceback.format_exc()}\n")
        summary.failed.append(f"{key}: {reason}")
        say(f"[{ds.name}] {tag}: FAILED — {reason}")


def _record_problem(folder: RunFolder, record: dict[str, Any], base: dict[str, Any], key: str, status: str, reason: str) -> None:
    folder.set_method_row({**base, "status": status, "reason": reason, "extra": {}})
    record["methods"][key]["status"] = status
    record["methods"][key]["reason"] = reason
