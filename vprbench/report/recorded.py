"""The datasets of a run, opened at report time from the spec and parameters ``run.json`` records —
for the figures and tables that need more than the run folder (the example strips' frames, the
tolerance curves' frame positions). A dataset that cannot be opened (moved, not on this machine, or
changed since the run) is ``None`` with the reason, for one note line.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from vprbench.store.run_reader import Run, RunSet

ROOTED_PRESETS = ("nordland", "gtav")


def recorded_dataset(rs: RunSet, run: Run, name: str) -> tuple[Any | None, str]:
    """:func:`open_recorded_dataset`, once per report (kept in ``rs.derived``)."""
    key = ("recorded_dataset", run.run_id, name)
    if key not in rs.derived:
        rs.derived[key] = open_recorded_dataset(run, name)
    return rs.derived[key]


def open_recorded_dataset(run: Run, name: str) -> tuple[Any | None, str]:
    """The dataset ``name`` of ``run``, opened from the spec and parameters in ``run.json``, and
    ``""`` — or ``None`` and why it cannot be opened (or differs from the run's frames)."""
    from vprbench.plugins.dataset_registry import dataset_kind, get_dataset
    from vprbench.errors import VprbenchError

    config = run.record.get("config") or {}
    recorded = (run.record.get("datasets") or {}).get(name) or {}
    for spec in config.get("datasets") or []:
        params = dict((config.get("dataset_config") or {}).get(spec) or {})
        if spec in ROOTED_PRESETS and config.get("data_root") and "root" not in params:
            params["root"] = config["data_root"]
        try:
            dataset_kind(spec)
            ds = get_dataset(spec, **params)
        except (VprbenchError, OSError) as exc:
            if Path(spec).name == name or spec == name or params.get("name") == name:
                return None, f"cannot open {spec} ({str(exc).splitlines()[0][:160]})"
            continue
        if ds.name != name:
            continue
        if recorded.get("fingerprint") and ds.fingerprint() != recorded["fingerprint"]:
            return None, f"its frames or ground truth at {spec} changed since the run"
        return ds, ""
    return None, "run.json names no dataset spec that opens as it"
