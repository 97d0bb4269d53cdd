"""The cost table: describe time per image, fit time, bytes per descriptor and match time per query.
"""
from __future__ import annotations

import pandas as pd

from vprbench.report.condition import condition_probes, probe_cell
from vprbench.report.tables.common import Table, aggregate, methods_in, fmt_quantity, status_notes
from vprbench.store.run_reader import RunSet


def cost_table(rs: RunSet) -> Table:
    """Inference time (ms/image), descriptor size (bytes), dimension and fit time per method."""
    keys = ["dataset", "method"]
    ok = rs.methods[rs.methods["status"] == "ok"]
    parts = [aggregate(ok, keys, col).rename(columns={"mean": col, "std": f"{col}_std",
                                                       "n": f"{col}_n"})
             for col in ("ms_per_image", "match_ms_per_query", "fit_seconds", "bytes_per_descriptor")]
    data = parts[0]
    for part in parts[1:]:
        data = data.merge(part, on=keys, how="outer")
    dims = ok.groupby(keys, sort=False).agg(descriptor_dim=("descriptor_dim", "first"),
                                            descriptor_dtype=("descriptor_dtype", "first"))
    timed = ok.assign(timed_on=[_timed_on(r) for r in ok.itertuples()]).groupby(keys, sort=False)["timed_on"].agg(
        lambda v: "; ".join(dict.fromkeys(v)))
    dims = dims.join(timed)
    data = data.merge(dims.reset_index(), on=keys, how="left")
    cells, notes = status_notes(rs)
    columns = ["ms / image", "match ms / query", "bytes / descriptor", "dim × dtype", "fit (s)", "timed on"]
    probes = condition_probes(rs)
    if not probes.empty:  # runs made before the probe existed keep their table
        columns.append("condition probe (chance)")
    index, lines = [], []
    by_key = {(r.dataset, r.method): r for r in data.itertuples()}
    for d in rs.dataset_order:
        for m in methods_in(rs, [d]):
            index.append(f"{rs.labels.get(m, m)} — {d}")
            r = by_key.get((d, m))
            if r is None:
                lines.append([cells.get((d, m), "n/a")] * len(columns))
                continue

            def cell(col: str) -> str:
                mean, std, n = getattr(r, col), getattr(r, f"{col}_std"), getattr(r, f"{col}_n")
                text = fmt_quantity(mean)
                if n > 1:
                    return f"{text} ± {fmt_quantity(std)} (n={n})" if std > 0 else f"{text} (n={n})"
                return text

            dim = f"{int(r.descriptor_dim)} × {r.descriptor_dtype}" if pd.notna(
                r.descriptor_dim) else "n/a"
            lines.append([cell("ms_per_image"), cell("match_ms_per_query"), cell("bytes_per_descriptor"), dim,
                          cell("fit_seconds"), r.timed_on])
            if not probes.empty:
                lines[-1].append(probe_cell(probes[(probes["dataset"] == d) & (probes["method"] == m)]))
    display = pd.DataFrame(lines, index=index, columns=columns, dtype=object)
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    data["method_label"] = data["method"].map(rs.labels)
    table_notes = ["ms / image: wall time of describe() per frame, measured in the run itself (on all test "
                   "frames it described, or on the sample in 'timed on' where its descriptors came from "
                   "the cache), on the device, torch thread count and batch size in 'timed on'; "
                   "match ms / query: wall time of the distances, both matchers and the metrics of the cells the "
                   "run computed, per query (n/a in runs written before it was recorded); "
                   "bytes / descriptor: stored size of one descriptor; fit (s): training "
                   "wall time of fit() as the run recorded it."]
    if not probes.empty:
        table_notes.append("condition probe (chance): accuracy of a fresh linear classifier that reads the condition "
                           "from the descriptors of training frames, scored on training places it never saw (grouped "
                           "folds; never the test split), beside chance (the share of the most frequent condition); "
                           "mean ± std over seeds and runs (docs/condition-invariance.md).")
        table_notes += sorted({f"condition probe of {rs.labels.get(p.method, p.method)} on {p.dataset}: n/a — {p.reason}"
                               for p in probes.itertuples() if p.reason})
    table_notes += [notes[k] for k in notes]
    return Table("cost", "Inference time, descriptor size and fit time", display, best, data,
                 table_notes)


def _timed_on(row) -> str:
    """``cpu, 2 threads, batch 64, 350 frames`` from a methods.csv row (older runs: ``n/a``)."""
    if not isinstance(getattr(row, "device", None), str) or not row.device:
        return "n/a"
    parts = [row.device]
    if pd.notna(row.threads):
        parts.append(f"{int(row.threads)} threads")
    if pd.notna(row.batch_size):
        parts.append(f"batch {int(row.batch_size)}")
    if pd.notna(row.timed_frames):
        parts.append(f"{int(row.timed_frames)} frames")
    return ", ".join(parts)
