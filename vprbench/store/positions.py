"""The test frames' positions of a run folder: what the report's tolerance curves measure distances
with on ``positions``/``utm`` ground truth, written by the run before the first cell of a dataset,
read back by the report (which never opens a dataset: docs/architecture.md invariant 6).

One file per dataset and condition, ``positions/<dataset>/<condition>.npy``
(:func:`~vprbench.store.run_format.positions_path`): ``(N_test, D)`` float64 metres (``D`` 1 along a
route, 2 or 3 for map coordinates), the positions the run's ground truth was built from, in test-split
order. Data, never code: written and read with ``allow_pickle=False``, and a file that is not such an
array (other shape or dtype, a row count other than the test frames ``run.json`` records, a NaN) is
refused with the reason.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.store.atomic import atomic_write
from vprbench.store.run_format import RUN_JSON, positions_path
from vprbench.store.run_record import read_run_record

#: The ground-truth kinds whose tolerance is a distance between stored positions.
POSITION_KINDS = ("positions", "utm")
#: What a run folder written before runs stored positions lacks, and the fix.
MISSING = "the run folder lacks positions/ (runs store them since 2026-12: rerun to get them)"


def write_positions(run: Path, dataset: str, condition: str, positions: np.ndarray) -> Path:
    """Store ``positions`` (``(N_test,)`` or ``(N_test, D)`` metres) of ``condition``'s test frames as
    ``(N_test, D)`` float64, atomically. Returns the file's path."""
    arr = np.asarray(positions, dtype=np.float64)
    arr = arr.reshape(len(arr), -1)
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    path = positions_path(run, dataset, condition)
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())
    return path


def recorded_test_frames(record: dict[str, Any], dataset: str, condition: str) -> int | None:
    """The number of test frames of ``condition`` that the run record (``run.json``, its field types
    checked by :func:`~vprbench.store.run_record.parse_run_record`) gives: its ``frames`` and
    ``split.test_frames`` (the last ``test_frames`` frames; ``None``: every frame); ``None`` where the
    record does not say."""
    info = (record.get("datasets") or {}).get(dataset) or {}
    n = (info.get("frames") or {}).get(condition)
    test = (info.get("split") or {}).get("test_frames")
    return n if n is None or test is None else test


def read_positions(run_path: Path, dataset: str, condition: str,
                   record: dict[str, Any] | None = None) -> tuple[np.ndarray | None, str]:
    """``((N_test, D) float64 positions, "")`` of ``condition``'s test frames from the run folder
    ``run_path``, or ``(None, why)``: the file is absent (:data:`MISSING`), is not a plain ``.npy``
    array (a pickle is never loaded), or is not ``(N_test, D)`` float64 with ``1 <= D <= 3``, finite,
    ``N_test`` the test frames ``run.json`` records (``record``: the parsed ``run.json``, read when
    not given)."""
    path = positions_path(run_path, dataset, condition)
    name = path.relative_to(Path(run_path)).as_posix()
    if not path.is_file():
        return None, MISSING
    fix = "the file was edited or damaged — rerun to write it again"
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        return None, f"{name} is not a plain .npy array of numbers ({str(exc).splitlines()[0][:120]}); {fix}"
    if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 2 or not 1 <= arr.shape[1] <= 3:
        return None, (f"{name} holds a {getattr(arr, 'dtype', type(arr).__name__)} array of shape "
                      f"{getattr(arr, 'shape', '?')}, not (N_test, D) float64 positions with D 1 to 3; {fix}")
    if record is None:
        record = read_run_record(Path(run_path) / RUN_JSON)
    n = recorded_test_frames(record, dataset, condition)
    if n is None:
        return None, f"run.json records no test-frame count of {dataset}/{condition} to check {name} against"
    if arr.shape[0] != n:
        return None, f"{name} holds {arr.shape[0]} positions, but run.json records {n} test frames; {fix}"
    if not np.isfinite(arr).all():
        return None, f"{name} holds {int((~np.isfinite(arr)).sum())} NaN or infinite values; {fix}"
    return arr, ""
