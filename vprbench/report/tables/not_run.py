"""What did not run, said once: one line per method that was skipped (e.g. no weights on this
machine) or failed on a dataset in every run, for the report's last section. The tables show only
what ran (:func:`~vprbench.report.tables.common.methods_in`), so this is the one place these
reasons appear.
"""
from __future__ import annotations

import re

from vprbench.store.run_reader import RunSet

NOT_RUN_TITLE = "Not run"
#: Longest reason shown; the full one is in the run folder (``methods.csv``, ``run.log``).
MAX_REASON = 240


def one_line(reason: object, method: str = "") -> str:
    """A reason as one line: whitespace (newlines of a multi-line message) collapsed, a leading
    ``<method>: `` dropped (the line names the method already), cut at :data:`MAX_REASON` characters with ``…``."""
    text = re.sub(r"\s+", " ", str(reason or "no reason recorded")).strip()
    text = text[len(method) + 2:] if method and text.startswith(f"{method}: ") else text
    return text if len(text) <= MAX_REASON else text[:MAX_REASON - 1].rstrip() + "…"


def not_run_lines(rs: RunSet) -> list[str]:
    """``<method> — <status>[ on <datasets>][ in run(s) <ids>]: <reason>``, one per method and reason,
    for every (dataset, method) with no ``ok`` row of ``methods.csv`` in any run (a method that failed
    after scoring some pairs keeps those values in the tables, its other cells read ``failed``, and
    its reason is here); ``on …`` only where the method is listed for some datasets of the report and
    not others, ``in run(s) …`` only where several runs are reported."""
    methods = rs.methods
    if methods.empty:
        return []
    ok = set(zip(methods.loc[methods["status"] == "ok", "dataset"], methods.loc[methods["status"] == "ok", "method"]))
    bad = methods[[(d, m) not in ok for d, m in zip(methods["dataset"], methods["method"])]]
    groups: dict[tuple[str, str, str], dict[str, list[str]]] = {}
    for r in bad.itertuples():
        entry = groups.setdefault((r.method, r.status, one_line(r.reason, r.base_method)), {"datasets": [], "runs": []})
        entry["datasets"].append(r.dataset)
        entry["runs"].append(r.run_id)
    lines = []
    for (method, status, reason), where in groups.items():
        datasets = list(dict.fromkeys(where["datasets"]))
        everywhere = set(datasets) >= set(rs.dataset_order)
        on = "" if everywhere else f" on {', '.join(datasets)}"
        runs = f" in run(s) {', '.join(dict.fromkeys(where['runs']))}" if len(rs.runs) > 1 else ""
        lines.append(f"{rs.labels.get(method, method)} — {status}{on}{runs}: {reason}")
    return lines
