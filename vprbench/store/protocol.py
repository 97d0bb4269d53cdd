"""A run's protocol card: per dataset, what its numbers are measurements *of*.

The questions users ask most about a benchmark number are about protocol, not methods: which
condition is the reference, which tolerance makes a match true, which queries recall counts, how
long SeqSLAM's sequences are, how many frames each split has, at what size each method saw them.
:func:`build_protocol` answers them from a run's record (plain data); the run stores the answer as
``run.json`` ``protocol`` and ``tables/protocol.csv`` (:data:`PROTOCOL_COLUMNS`,
``docs/results-format.md``), the report shows it first. Runs whose protocols differ on a dataset
are never averaged into one column (docs/architecture.md invariant 3):
:func:`protocol_differences` names the field for :func:`~vprbench.store.run_reader.merge_runs`.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pandas as pd

from vprbench.store.atomic import atomic_write_text

NOT_RECORDED = "not recorded"
PROTOCOL_CSV = Path("tables") / "protocol.csv"
#: ``tables/protocol.csv``'s columns, one row per dataset.
PROTOCOL_COLUMNS = ("dataset", "reference", "query", "pairs", "direction", "ground_truth", "tolerance",
                    "tolerance_unit", "soft", "recall_over", "matchers", "ds", "speeds", "train_frames",
                    "test_frames", "input_size")
#: Fields that change what a number means: runs that differ in one on a shared dataset are not averaged.
#: (recall_over, soft, the matcher settings and ordered_pairs are checked by their own rules in the reader.)
COMPARED = ("ground_truth", "tolerance", "tolerance_unit", "train_frames", "test_frames")

_TOLERANCE = {"aligned": ("tolerance_frames", "frames"), "positions": ("radius_m", "m"), "utm": ("radius_m", "m")}


def _tolerance(ground_truth: dict) -> tuple[Any, str]:
    """``(tolerance, unit)`` of a ``run.json`` ``ground_truth`` record (``(None, "")`` for explicit lists)."""
    key, unit = _TOLERANCE.get(str(ground_truth.get("kind")), (None, ""))
    return (ground_truth.get(key), unit) if key else (None, "")


def build_protocol(record: dict[str, Any], input_sizes: dict[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """``run.json`` ``protocol``: one entry per dataset of ``record`` (a run record: its ``datasets``,
    ``config`` and ``scoring``), with ``input_sizes`` (``{method: "W×H colour"}``) where the run knows them.

    Each entry: ``reference``/``query`` (the conditions, in pair order), ``pairs`` (``[[ref, query], …]``),
    ``direction``, ``ground_truth`` (kind), ``tolerance`` with ``tolerance_unit`` (``frames``, ``m``, or ``""``
    where the ground truth lists its matches), ``soft`` (``metrics.soft_ground_truth`` where the ground
    truth has soft references, else ``none``), ``recall_over``, ``matchers``, ``ds`` and ``speeds``
    (SeqSLAM's sequence length in frames and its speed range), ``train_frames``/``test_frames`` (per
    traversal; ``None``: every frame, ``not recorded`` in runs whose record lacks the split) and ``input_size``.
    """
    config = record.get("config") or {}
    matcher = config.get("matcher") or {}
    scoring = [m.get("name") for m in (record.get("scoring") or {}).get("matchers") or [] if isinstance(m, dict)]
    speeds = None
    if matcher.get("v_min") is not None:
        speeds = f"{matcher.get('v_min')}–{matcher.get('v_max')} step {matcher.get('v_step')} ({matcher.get('speeds')})"
    out = {}
    for name, info in (record.get("datasets") or {}).items():
        info = info or {}  # field types: checked where run.json is read (vprbench.store.run_record)
        gt = info.get("ground_truth") or {}
        pairs = [list(p) for p in info.get("pairs") or []]
        if not pairs and isinstance(info.get("conditions"), list):  # runs written before pairs were recorded
            make = itertools.permutations if config.get("ordered_pairs") else itertools.combinations
            pairs = [list(p) for p in make(info["conditions"], 2)]
        tolerance, unit = _tolerance(gt)
        split = info.get("split") or {}
        out[name] = {
            "reference": list(dict.fromkeys(p[0] for p in pairs)), "query": list(dict.fromkeys(p[1] for p in pairs)),
            "pairs": pairs,
            "direction": ("ordered pairs: each condition as reference and as query" if config.get("ordered_pairs")
                          else "in each pair the earlier-named condition is the reference"),
            "ground_truth": gt.get("kind"), "tolerance": tolerance, "tolerance_unit": unit,
            "soft": info.get("soft_ground_truth") or ("skip" if gt.get("soft") else "none"),
            "recall_over": info.get("recall_over") or "matchable",
            "matchers": scoring or list(config.get("matchers") or []) or ["seqslam", "single"],
            "ds": matcher.get("ds"), "speeds": speeds,
            "train_frames": split.get("train_frames", NOT_RECORDED), "test_frames": split.get("test_frames", NOT_RECORDED),
            "input_size": dict(input_sizes or {}),
        }
    return out


def protocol_of(record: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The run's ``protocol`` record, or for runs written before it, what :func:`build_protocol`
    makes of their ``datasets`` and ``config`` (no input sizes)."""
    return record.get("protocol") or build_protocol(record)


def _text(value: Any) -> Any:
    if isinstance(value, dict):
        return "; ".join(f"{k} {v}" for k, v in value.items())
    if isinstance(value, list):
        return "; ".join(" → ".join(map(str, v)) if isinstance(v, list) else str(v) for v in value)
    return value


def protocol_rows(record: dict[str, Any]) -> pd.DataFrame:
    """:data:`PROTOCOL_COLUMNS`, one row per dataset of the run ``record`` (lists joined with ``; ``,
    pairs as ``ref → query``)."""
    rows = [{"dataset": name, **{k: _text(v) for k, v in entry.items()}} for name, entry in protocol_of(record).items()]
    frame = pd.DataFrame(rows, columns=list(PROTOCOL_COLUMNS))
    extra = [c for c in (pd.DataFrame(rows).columns if rows else []) if c not in PROTOCOL_COLUMNS]
    return frame if not extra else pd.concat([frame, pd.DataFrame(rows)[extra]], axis=1)


def write_protocol_csv(folder: Path, record: dict[str, Any]) -> Path:
    """Write ``folder/tables/protocol.csv`` from the run ``record`` and return its path."""
    path = Path(folder) / PROTOCOL_CSV
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, protocol_rows(record).to_csv(index=False))
    return path


def _shown(entry: dict[str, Any], key: str) -> str:
    value = entry.get(key)
    if key == "tolerance" and value is not None and entry.get("tolerance_unit"):
        return f"{value} {entry['tolerance_unit']}"
    return "none" if value is None else str(value)


def protocol_differences(runs) -> list[str]:
    """``<field> on <dataset>: <run>=<value>, …`` for every field of :data:`COMPARED` on which runs that
    share a dataset disagree (``runs``: :class:`~vprbench.store.run_reader.Run` objects)."""
    per: dict[str, dict[str, dict[str, Any]]] = {}
    for run in runs:
        for dataset, entry in protocol_of(run.record).items():
            per.setdefault(dataset, {})[run.run_id] = entry or {}
    out = []
    for dataset, by_run in per.items():
        for key in COMPARED:
            if key == "tolerance_unit" and any(f.startswith(f"tolerance on {dataset}:") for f in out):
                continue  # the tolerance's line already shows both units
            shown = {rid: _shown(entry, key) for rid, entry in by_run.items()}
            if len(by_run) > 1 and len(set(shown.values())) > 1:
                out.append(f"{key} on {dataset}: " + ", ".join(f"{rid}={v}" for rid, v in shown.items()))
    return out
