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
from typing import Any

import numpy as np
import torch

from vprbench.datasets import Dataset, get_dataset

from .cache import fingerprint
from .config import RunConfig
from .descriptors import degenerate_warnings, describe_dataset
from .distances import pairwise_distances
from .errors import ConfigError, MethodError, MethodUnavailable, VprbenchError
from .evaluate import evaluate_cell
from .fitting import ensure_fitted
from .method import Method
from .pairs import pair_labels
from .progress import logging_to, progress, say
from .provenance import git_commit, machine, source_info, versions
from .registry import create_method, list_methods, load_plugin, method_class, method_source
from .results import RunFolder, find_resumable, new_run_id
from .tensors import resolve_device

#: Presets that read a user-supplied root (``--data-root``).
ROOTED_PRESETS = ("nordland", "gtav")


@dataclass
class RunSummary:
    path: Path
    failed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    resumed: bool = False


def resolve_method_names(cfg: RunConfig) -> list[str]:
    """Expand ``all`` and check every name (plugins must be loaded first)."""
    names: list[str] = []
    for name in cfg.methods:
        for n in (list_methods() if name == "all" else [name]):
            method_class(n)  # raises MethodError with the known names
            if n not in names:
                names.append(n)
    unknown_cfg = sorted(set(cfg.method_config) - set(list_methods()))
    if unknown_cfg:
        raise ConfigError(f"parameters given for unknown method(s) {', '.join(unknown_cfg)}; known: {', '.join(list_methods())}")
    return names


def load_datasets(cfg: RunConfig) -> list[Dataset]:
    out = []
    for spec in cfg.datasets:
        params = cfg.dataset_params(spec)
        if spec in ROOTED_PRESETS and cfg.data_root and "root" not in params:
            params["root"] = cfg.data_root
        out.append(get_dataset(spec, **params))
    names = [d.name for d in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"two datasets share a name ({', '.join(names)}); give one a name with --set dataset.<spec>.name=…")
    known = {*cfg.datasets, *(Path(s).name for s in cfg.datasets), *names}
    stray = sorted(k for k in cfg.dataset_config if k != "*" and k not in known)
    if stray:  # a typo here would silently leave the dataset at its defaults
        raise ConfigError(f"parameters given for dataset(s) {', '.join(stray)}, which this run does not use; "
                          f"its datasets are {', '.join(cfg.datasets)} (a section names a dataset by name, "
                          "folder name or spec)")
    return out


def make_method(name: str, cfg: RunConfig) -> Method:
    return create_method(name, cfg.method_config.get(name), device=cfg.device, seed=cfg.seed)


def largest_ds(n_queries: int) -> int:
    """Largest ``ds`` for which SeqSLAM scores a query of ``n_queries`` (odd ``ds`` is made even)."""
    return max((n_queries - 1) // 2 * 2, 0)


def check_matcher_fits(cfg: RunConfig, datasets: list[Dataset]) -> None:
    """SeqSLAM scores a query only with ``ds/2`` queries either side: refuse test splits too short."""
    need = cfg.matcher.min_queries()
    for ds in datasets:
        for ref, query in ds.condition_pairs(cfg.ordered_pairs):
            n = len(ds.indices(query, "test"))
            if n < need:
                raise ConfigError(
                    f"dataset {ds.name!r}: the test split of {query!r} has {n} frames, but SeqSLAM with ds={cfg.matcher.ds} "
                    f"needs at least {need} to score any query; lower --set matcher.ds=… (at most {largest_ds(n)}) "
                    "or use more test frames"
                )


#: Ground truth under which a query's true matches cover more than this share of the references
#: makes every method look good (a tolerance or radius as wide as the split).
MAX_TRUE_SHARE = 0.5


def check_ground_truth(cfg: RunConfig, datasets: list[Dataset]) -> None:
    """Refuse ground truth that cannot separate methods: true matches covering most references."""
    for ds in datasets:
        for ref, query in ds.condition_pairs(cfg.ordered_pairs):
            gt = ds.ground_truth(ref, query)
            share = float(np.mean([len(m) for m in gt.matches])) / max(gt.n_ref, 1) if gt.n_query else 0.0
            if share > MAX_TRUE_SHARE:
                raise ConfigError(
                    f"dataset {ds.name!r} ({ref} → {query}): each query has on average {share:.0%} of the "
                    f"{gt.n_ref} references as true matches, so any method would score near-perfectly; lower "
                    "the tolerance (--set dataset.tolerance=…) or radius, or use more test frames"
                )


def prepare_run(cfg: RunConfig) -> tuple[list[str], list[Dataset]]:
    """Everything that can be checked before work starts: plugins, device, method names and
    parameters (also of methods given parameters but not selected), datasets, matcher vs. splits.

    Returns the method names and the loaded datasets; ``cfg.device`` is resolved (``auto``).
    """
    for plugin in cfg.plugins:
        load_plugin(plugin)
    cfg.device = str(resolve_device(cfg.device))
    names = resolve_method_names(cfg)
    for n in dict.fromkeys([*names, *cfg.method_config]):  # bad values surface now, not mid-run
        make_method(n, cfg)
    datasets = load_datasets(cfg)
    check_matcher_fits(cfg, datasets)
    check_ground_truth(cfg, datasets)
    return names, datasets


def describe_conditions(ds: Dataset, cfg: RunConfig) -> list[str]:
    """Lines for the run log: which condition is the reference, in which order frames are taken."""
    pairs = ds.condition_pairs(cfg.ordered_pairs)
    labels = pair_labels(ds.conditions, pairs)
    if cfg.ordered_pairs:
        order = f"conditions {', '.join(ds.conditions)} (every ordered pair)"
    elif len(ds.conditions) == 2:
        order = f"reference {ds.conditions[0]}, query {ds.conditions[1]}"
    else:
        order = f"conditions {', '.join(ds.conditions)} (in each pair the earlier-named one is the reference)"
    lines = [f"[{ds.name}] {order}; pairs: " + ", ".join(f"{labels[p]} = {p[0]} → {p[1]}" for p in pairs)]
    for ref, query in pairs:
        gt = ds.ground_truth(ref, query)
        missing = gt.n_query - int(gt.has_match.sum())
        if missing:
            lines.append(f"[{ds.name}] {labels[(ref, query)]}: {missing} of {gt.n_query} queries have no true match "
                         "(they stay in the PR curve as possible false positives)")
    return lines


def dataset_notes(ds: Dataset, shown: set[str]) -> list[str]:
    """The dataset's notes (reference, frame order, ignored files, mixed sizes) not yet shown."""
    new = [n for n in getattr(ds, "order_notes", []) if n not in shown]
    shown.update(new)
    return [f"[{ds.name}] {n}" for n in new]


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
    out_dir = Path(out_dir)
    path = out_dir / run_id if run_id else (find_resumable(out_dir, config_fp) if resume else None)
    resumed = path is not None and (path / "run.json").is_file()
    path = path or out_dir / new_run_id()
    path.mkdir(parents=True, exist_ok=True)
    folder = RunFolder(path)
    record = folder.read_record() if resumed else {}
    record.update({
        "run_id": folder.run_id,
        "created": record.get("created") or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "status": "partial",
        "command": command,
        "config": config_dict,
        "config_fingerprint": config_fp,
        "seed": cfg.seed,
        "datasets": {d.name: d.info() for d in datasets},
        "methods": record.get("methods", {}),
        "versions": versions(),
        "git_commit": git_commit(),
        "source": source_info(),
        "machine": machine(),
        "timings": record.get("timings", {}),
    })
    folder.write_record(record)
    summary = RunSummary(path, resumed=resumed)
    with logging_to(path / "run.log"):
        say(f"run {folder.run_id}: {command or 'vprbench run'}")
        if resumed:
            say(f"resuming run {folder.run_id} ({len(folder.done_cells())} cells already done)")
        t_start = time.perf_counter()
        for ds in datasets:
            shown: set[str] = set()
            for line in describe_conditions(ds, cfg) + dataset_notes(ds, shown):
                say(line)
            for name in names:
                _run_method(name, ds, cfg, folder, record, summary)
                folder.write_record(record)
                for line in dataset_notes(ds, shown):  # e.g. mixed image sizes, seen when frames load
                    say(line)
        record["timings"]["total_seconds"] = record["timings"].get("total_seconds", 0.0) + time.perf_counter() - t_start
        record["status"] = "complete"
        record["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        folder.write_record(record)
    return summary


def _run_method(name: str, ds: Dataset, cfg: RunConfig, folder: RunFolder, record: dict[str, Any],
                summary: RunSummary) -> None:
    key = f"{ds.name}/{name}"
    pairs = ds.condition_pairs(cfg.ordered_pairs)
    done = folder.done_cells()
    prior = folder.method_row(ds.name, name)
    if prior and prior.get("status") == "ok" and all((ds.name, name, r, q) in done for r, q in pairs):
        return
    method = make_method(name, cfg)
    base = {"dataset": ds.name, "method": name, "method_label": method.label, "learned": method.learned}
    record["methods"][key] = {"status": "running", "reason": None, "label": method.label, "learned": method.learned,
                              "config": method.config_dict(), "fingerprint": method.fingerprint(),
                              "metric": method.metric, "source": method_source(name)}
    try:
        if method.learned and not ds.has_train():
            raise MethodUnavailable(f"dataset {ds.name!r} has no training frames for the learned method {name!r}")
        method.prepare()  # e.g. missing weights: skip before rendering or decoding any frame
        fit = ensure_fitted(method, ds)
        if fit.checkpoint is not None:
            say(f"[{ds.name}] {name}: {'loaded' if fit.from_cache else 'trained'} checkpoint {fit.checkpoint}")
        folder.write_training_log(ds.name, name, method.training_log)
        tag = fingerprint([fit.checkpoint.stat().st_mtime_ns, fit.checkpoint.stat().st_size], 8) if fit.checkpoint else ""
        described = describe_dataset(method, ds, checkpoint_tag=tag)
        warnings = degenerate_warnings(described.descriptors, method.metric)
        for w in warnings:
            say(f"[{ds.name}] {name}: WARNING — {w}")
        extra = method.test_metrics({c: ds.frames(c, "test", method.input_size, method.color) for c in ds.conditions})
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
        for ref, query in progress(pairs, desc=f"{ds.name} · {name}", unit="pair", leave=False):
            if (ds.name, name, ref, query) in done:
                continue
            D = pairwise_distances(described.descriptors[ref], described.descriptors[query], method.metric)
            if not np.isfinite(D).all():
                raise MethodError(f"method {name!r}: the {method.metric} distances between {ref!r} and {query!r} "
                                  f"have {int((~np.isfinite(D)).sum())} NaN/inf values; check its descriptors")
            rows, curves = evaluate_cell(D, ds.ground_truth(ref, query), cfg.matcher, cfg.single_confidence)
            cell = {**base, "ref_condition": ref, "query_condition": query, "pair": labels[(ref, query)]}
            folder.add_cell([{**cell, "matcher": m, **vals} for m, vals in rows.items()], curves, ds.name, name, ref, query)
            for m, vals in rows.items():
                if vals["status"] != "ok":
                    say(f"[{ds.name}] {name} {labels[(ref, query)]} {m}: n/a — {vals['reason']}")
            seq_aucs.append(rows["seqslam"]["auc"])
        record["methods"][key]["status"] = "ok"
        finite = [a for a in seq_aucs if np.isfinite(a)]
        mean = f"mean sequence AUC {np.mean(finite):.3f} over {len(finite)} pairs, " if finite else ""
        cached = " (descriptors from cache; describe timed on a sample)" if described.from_cache and \
            len(described.from_cache) == len(ds.conditions) else ""
        say(f"[{ds.name}] {method.label}: {mean}{described.ms_per_image:.2f} ms/image{cached}")
    except MethodUnavailable as exc:
        _record_problem(folder, record, base, key, "skipped", str(exc))
        summary.skipped.append(f"{key}: {exc}")
        say(f"[{ds.name}] {name}: skipped — {exc}")
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - one method's failure must not lose the others' work
        reason = str(exc) if isinstance(exc, VprbenchError) else f"{type(exc).__name__}: {exc}"
        _record_problem(folder, record, base, key, "failed", reason)
        if not isinstance(exc, VprbenchError):
            with open(folder.path / "errors.log", "a") as fh:
                fh.write(f"--- {key}\n{traceback.format_exc()}\n")
        summary.failed.append(f"{key}: {reason}")
        say(f"[{ds.name}] {name}: FAILED — {reason}")


def _record_problem(folder: RunFolder, record: dict[str, Any], base: dict[str, Any], key: str, status: str, reason: str) -> None:
    folder.set_method_row({**base, "status": status, "reason": reason, "extra": {}})
    record["methods"][key]["status"] = status
    record["methods"][key]["reason"] = reason
