"""The condition probe of every method, from ``run.json`` (``methods.<key>.diagnostics``,
``docs/results-format.md``): one row per run × dataset × method × seed, for the cost table's
"condition probe (chance)" column and the ``condition_probe_vs_auc`` figure.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.store.run_format import method_key
from vprbench.store.run_reader import RunSet

COLUMNS = ["run_id", "dataset", "method", "seed", "probe", "chance", "reason"]


def seed_key(value) -> str:
    """A ``methods.csv`` seed as ``method_key`` wants it: ``""`` for none, ``"3"`` for 3 or 3.0."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)) or str(value) in ("", "nan"):
        return ""
    try:
        return str(int(float(value)))
    except ValueError:
        return str(value)


def _number(value) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")


def condition_probes(rs: RunSet) -> pd.DataFrame:
    """``COLUMNS``: each scored method's probe accuracy and chance in [0, 1] (NaN where the run has
    none), and the reason the run recorded where it could make none (``""`` otherwise)."""
    ok = rs.methods[rs.methods["status"] == "ok"]
    rows = []
    for r in ok.itertuples():
        entry = ((rs.run(r.run_id).record.get("methods") or {}).get(method_key(r.dataset, r.base_method, seed_key(r.seed)))
                 or {})
        diag = entry.get("diagnostics") if isinstance(entry.get("diagnostics"), dict) else {}
        if "condition_probe" not in diag:
            continue  # a run made before the probe existed
        reason = diag.get("condition_probe_reason")
        rows.append([r.run_id, r.dataset, r.method, seed_key(r.seed), _number(diag.get("condition_probe")),
                     _number(diag.get("condition_probe_chance")), reason if isinstance(reason, str) else ""])
    return pd.DataFrame(rows, columns=COLUMNS)


def probe_cell(rows: pd.DataFrame) -> str:
    """``0.972 (0.250)``; ``0.972 ± 0.010 (0.250, n=3)`` over seeds and runs; ``n/a`` without one."""
    values = rows["probe"].dropna()
    if values.empty:
        return "n/a"
    chance = rows.loc[values.index, "chance"]
    chances = ", ".join(dict.fromkeys(f"{c:.3f}" for c in chance))
    if len(values) > 1:
        return f"{values.mean():.3f} ± {values.std(ddof=1):.3f} ({chances}, n={len(values)})"
    return f"{values.iloc[0]:.3f} ({chances})"
