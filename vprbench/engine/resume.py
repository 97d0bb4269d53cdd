"""Which run folder a run writes to, and whether it may resume one (docs/architecture.md invariant 2: a run
folder belongs to one configuration and one set of inputs).

Every cell records what it was computed from — the fingerprints of its dataset (the frames'
content), its method (config, seed, code) and the runtime (torch version, threads, device) — in
``run.json`` (``inputs``) and in its ``metrics.csv`` rows (``inputs_fingerprint``). A run resumes a
folder only where its configuration and every finished cell's inputs are what it would compute
now: an explicit ``--run-id`` that does not match is refused with what differs; an automatic
resume skips such folders and starts a new run.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vprbench.store.cache import fingerprint
from vprbench.errors import ConfigError, RunFolderError
from vprbench.progress import say
from vprbench.store.run_writer import RunFolder, new_run_id
from vprbench.store.path_names import check_run_id
from vprbench.store.run_format import RUN_JSON, method_key, run_folders
from vprbench.store.run_record import read_run_record
from vprbench.store.atomic import check_writable_folder

Inputs = dict[str, dict[str, Any]]  # "<dataset>/<method>[@seed<k>]" → {"dataset": fp, "method": fp, "runtime": {...}}
INPUT_LABELS = {"dataset": "the dataset's frames or ground truth", "method": "the method's config, seed or code",
                "runtime": "torch version, threads or device"}


def cell_inputs(dataset, method) -> dict[str, Any]:
    """What a (dataset, method) cell is computed from."""
    return {"dataset": dataset.fingerprint(), "method": method.fingerprint(), "runtime": method.runtime_identity()}


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def differences(record: dict[str, Any], config: dict[str, Any], inputs: Inputs, folder: RunFolder) -> list[str]:
    """What differs between a run folder and the run about to write to it (empty: resumable)."""
    out = []
    old_cfg, new_cfg = _flat(json.loads(json.dumps(record.get("config") or {}, default=str))), _flat(
        json.loads(json.dumps(config, default=str)))
    for key in sorted(set(old_cfg) | set(new_cfg)):
        if old_cfg.get(key) != new_cfg.get(key):
            out.append(f"{key} {old_cfg.get(key)!r} → {new_cfg.get(key)!r}")
    old_inputs = record.get("inputs") or {}
    done = {method_key(r["dataset"], r["method"], r.get("seed", "")): str(r.get("inputs_fingerprint", ""))
            for r in folder.metrics}
    for key, stored in sorted(done.items()):
        now = inputs.get(key)
        if now is None or stored == fingerprint(now):
            continue
        before = old_inputs.get(key) or {}
        what = [label for part, label in INPUT_LABELS.items() if before and before.get(part) != now.get(part)]
        out.append(f"{key}: {', '.join(what) or 'its inputs'} changed since its cells were computed")
    return out


def open_run_folder(out_dir: Path, run_id: str | None, resume: bool, config: dict[str, Any],
                    inputs: Inputs) -> tuple[RunFolder, bool]:
    """The run folder to write (created) and whether it resumes an earlier run.

    Raises:
        OutputError: ``out_dir`` cannot hold run folders.
        ConfigError: ``run_id`` names a folder of another configuration or other inputs, or
            (with ``resume=False``) a folder that already holds a run.
        RunFolderError: ``run_id`` names a folder whose ``run.json`` or tables are damaged (other
            folders so damaged are skipped with a warning line each).
    """
    out_dir = Path(out_dir)
    check_writable_folder(out_dir, "results folder", "--out")
    if run_id is not None:
        path = out_dir / check_run_id(run_id)
        if (path / RUN_JSON).is_file():
            if not resume:
                raise ConfigError(f"run folder {path} already holds a run; pass another --run-id, or remove the "
                                  "folder to start it afresh")
            folder = RunFolder(path)
            diff = differences(folder.read_record(), config, inputs, folder)
            if diff:
                raise ConfigError(f"run folder {path} was computed with other settings or inputs ({'; '.join(diff)}); "
                                  "a folder holds one configuration: pass a new --run-id (or --no-resume without "
                                  "--run-id) to start another run")
            return folder, True
        path.mkdir(parents=True, exist_ok=True)
        return RunFolder(path), False
    if resume:
        for path in reversed(run_folders(out_dir)):
            try:  # a damaged sibling folder is no reason to refuse this run: it is named and passed over
                record = read_run_record(path / RUN_JSON)
                if record.get("status") != "partial" or record.get("config_fingerprint") != fingerprint(config):
                    continue
                folder = RunFolder(path)
            except RunFolderError as exc:
                say(f"warning: skipped the run folder {path} while looking for a partial run to resume: {exc}")
                continue
            diff = differences(record, config, inputs, folder)
            if not diff:
                return folder, True
            say(f"not resuming the partial run {path.name}: {'; '.join(diff)}; starting a new run")
    path = out_dir / new_run_id()
    path.mkdir(parents=True, exist_ok=True)
    return RunFolder(path), False
