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
from tqdm.auto import tqdm

from vprbench.datasets import Dataset, get_dataset, pair_label

from .cache import fingerprint
from .config import RunConfig
from .descriptors import describe_dataset
from .distances import pairwise_distances
from .errors import ConfigError, MethodUnavailable, VprbenchError
from .evaluate import evaluate_cell
from .fitting import ensure_fitted
from .method import Method
from .provenance import git_commit, machine, versions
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
    return out


def make_method(name: str, cfg: RunConfig) -> Method:
    return create_method(name, cfg.method_config.get(name), device=cfg.device, seed=cfg.seed)


def run(cfg: RunConfig, out_dir: Path, *, run_id: str | None = None, resume: bool = True, command: str = "") -> RunSummary:
    """Run the benchmark described by ``cfg`` into ``out_dir/<run-id>``.

    A partial run with the same config is resumed unless ``resume`` is false or ``run_id`` names
    another folder. Errors in the configuration, datasets or method names are raised before any
    work starts; a method that fails or is unavailable is recorded and the others go on.
    """
    for plugin in cfg.plugins:
        load_plugin(plugin)
    resolve_device(cfg.device)
    names = resolve_method_names(cfg)
    datasets = load_datasets(cfg)
    for n in names:  # config errors (unknown parameters, bad values) surface now, not mid-run
        make_method(n, cfg)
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
        "machine": machine(),
        "timings": record.get("timings", {}),
    })
    folder.write_record(record)
    if resumed:
        tqdm.write(f"resuming run {folder.run_id} ({len(folder.done_cells())} cells already done)")
    summary = RunSummary(path, resumed=resumed)
    t_start = time.perf_counter()
    for ds in datasets:
        for name in names:
            _run_method(name, ds, cfg, folder, record, summary)
            folder.write_record(record)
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
            tqdm.write(f"[{ds.name}] {name}: {'loaded' if fit.from_cache else 'trained'} checkpoint {fit.checkpoint}")
        folder.write_training_log(ds.name, name, method.training_log)
        tag = fingerprint([fit.checkpoint.stat().st_mtime_ns, fit.checkpoint.stat().st_size], 8) if fit.checkpoint else ""
        described = describe_dataset(method, ds, checkpoint_tag=tag)
        extra = method.test_metrics({c: ds.frames(c, "test", method.input_size, method.color) for c in ds.conditions})
        any_desc = next(iter(described.descriptors.values()))
        folder.set_method_row({**base, "status": "ok", "reason": "", "ms_per_image": described.ms_per_image,
                               "fit_seconds": fit.fit_seconds, "bytes_per_descriptor": any_desc.shape[1] * any_desc.itemsize,
                               "descriptor_dim": any_desc.shape[1], "descriptor_dtype": str(any_desc.dtype),
                               "n_described": described.n_frames, "extra": extra})
        record["timings"][key] = {"fit_seconds": fit.fit_seconds, "fit_from_cache": fit.from_cache,
                                  "describe_seconds": described.seconds, "ms_per_image": described.ms_per_image}
        seq_aucs = []
        for ref, query in tqdm(pairs, desc=f"{ds.name} · {name}", unit="pair", leave=False):
            if (ds.name, name, ref, query) in done:
                continue
            D = pairwise_distances(described.descriptors[ref], described.descriptors[query], method.metric)
            rows, curves = evaluate_cell(D, ds.ground_truth(ref, query), cfg.matcher, cfg.single_confidence)
            cell = {**base, "ref_condition": ref, "query_condition": query, "pair": pair_label(ref, query)}
            folder.add_cell([{**cell, "matcher": m, **vals} for m, vals in rows.items()], curves, ds.name, name, ref, query)
            seq_aucs.append(rows["seqslam"]["auc"])
        record["methods"][key]["status"] = "ok"
        mean = f"mean sequence AUC {np.mean(seq_aucs):.3f} over {len(seq_aucs)} pairs, " if seq_aucs else ""
        tqdm.write(f"[{ds.name}] {method.label}: {mean}{described.ms_per_image:.2f} ms/image")
    except MethodUnavailable as exc:
        _record_problem(folder, record, base, key, "skipped", str(exc))
        summary.skipped.append(f"{key}: {exc}")
        tqdm.write(f"[{ds.name}] {name}: skipped — {exc}")
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - one method's failure must not lose the others' work
        reason = str(exc) if isinstance(exc, VprbenchError) else f"{type(exc).__name__}: {exc}"
        _record_problem(folder, record, base, key, "failed", reason)
        if not isinstance(exc, VprbenchError):
            with open(folder.path / "errors.log", "a") as fh:
                fh.write(f"--- {key}\n{traceback.format_exc()}\n")
        summary.failed.append(f"{key}: {reason}")
        tqdm.write(f"[{ds.name}] {name}: FAILED — {reason}")


def _record_problem(folder: RunFolder, record: dict[str, Any], base: dict[str, Any], key: str, status: str, reason: str) -> None:
    folder.set_method_row({**base, "status": status, "reason": reason, "extra": {}})
    record["methods"][key]["status"] = status
    record["methods"][key]["reason"] = reason
