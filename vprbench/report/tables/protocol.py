"""The protocol card: per dataset, the reference and query conditions, the ground truth and its
tolerance, the recall denominator, SeqSLAM's sequence length and speeds, the splits and each
method's input size — first on the page, so that no number is read without what it measures.

Rows are the protocol's fields, columns the datasets (one per dataset, or one per run where merged
runs differ on it — the reader refuses to average those, :mod:`vprbench.store.protocol`). ``data``
(``tables/protocol.csv``) holds :data:`~vprbench.store.protocol.PROTOCOL_COLUMNS`, one row per
dataset (and per run when several runs are reported: column ``run_id``).
"""
from __future__ import annotations

import pandas as pd

from vprbench.report.tables.common import Table
from vprbench.store.protocol import protocol_of, protocol_rows
from vprbench.store.run_reader import RunSet

RECALL_OVER = {"matchable": "queries with a true match", "all": "every query"}


def _ground_truth(entry: dict) -> str:
    kind, tol, unit = entry.get("ground_truth"), entry.get("tolerance"), entry.get("tolerance_unit")
    if kind is None:
        return "not recorded"
    if tol is None:
        return f"{kind} (true matches as listed by the dataset)"
    return f"{kind}, within {tol} {unit}" if unit == "m" else f"{kind}, ±{tol} {unit}"


def _frames(value) -> str:
    return "every frame (before the test split)" if value is None else str(value)


def _card(entry: dict, ran: list[str], labels: dict[str, str]) -> dict[str, str]:
    """The display column of one dataset's protocol ``entry`` (``ran``: the methods that ran on it)."""
    pairs = ", ".join(f"{r} → {q}" for r, q in entry.get("pairs") or [])
    soft = entry.get("soft") or "none"
    card = {
        "reference → query": pairs or "not recorded",
        "direction": str(entry.get("direction") or ""),
        "ground truth": _ground_truth(entry),
        "soft references": "none" if soft == "none" else f"{soft} (metrics.soft_ground_truth)",
        "recall@N over": f"{entry.get('recall_over')} ({RECALL_OVER.get(str(entry.get('recall_over')), '?')})",
        "matchers": ", ".join(map(str, entry.get("matchers") or [])),
        "SeqSLAM ds (frames)": "not recorded" if entry.get("ds") is None else str(entry.get("ds")),
        "SeqSLAM speeds": str(entry.get("speeds") or "not recorded"),
        "train frames / traversal": _frames(entry.get("train_frames")),
        "test frames / traversal": _frames(entry.get("test_frames")),
    }
    sizes = entry.get("input_size") or {}
    for m in ran:
        base = m.partition("@")[0]
        card[f"input: {labels.get(m, m)}"] = str(sizes.get(base, "not recorded"))
    return card


def protocol_table(rs: RunSet) -> Table:
    """The protocol card of every dataset of ``rs`` (see the module docstring)."""
    columns: dict[str, dict[str, str]] = {}
    data = []
    ok = rs.methods[rs.methods["status"] == "ok"]
    for d in rs.dataset_order:
        ran = list(dict.fromkeys(m for m in rs.method_order if m in set(ok.loc[ok["dataset"] == d, "method"])))
        per_run = {r.run_id: protocol_of(r.record)[d] for r in rs.runs if d in protocol_of(r.record)}
        cards = {rid: _card(e, ran, rs.labels) for rid, e in per_run.items()}
        if len({tuple(c.items()) for c in cards.values()}) <= 1:
            columns[d] = next(iter(cards.values()), {})
        else:
            columns.update({f"{d} [{rid}]": c for rid, c in cards.items()})
    for run in rs.runs:
        rows = protocol_rows(run.record)
        data.append(rows.assign(run_id=run.run_id) if len(rs.runs) > 1 else rows)
    fields = list(dict.fromkeys(k for c in columns.values() for k in c))
    display = pd.DataFrame({col: [c.get(f, "") for f in fields] for col, c in columns.items()}, index=fields, dtype=object)
    display.index.name = "protocol"
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    notes = ["reference → query: each condition pair, reference first; ground truth: what makes a best match "
             "true; recall@N over: the denominator of R@N (the PR curve, AUC, R@100P and EP always divide by the "
             "queries with a true match); input: the frame size (width × height, pixels) and colour each method "
             "described; frames per traversal: the split of each condition's frames (test frames are the last ones)."]
    return Table("protocol", "Protocol", display, best,
                 pd.concat(data, ignore_index=True) if data else pd.DataFrame(), notes)
