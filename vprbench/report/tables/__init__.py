"""The report's tables, built with pandas from a :class:`~vprbench.store.run_reader.RunSet`.

Each table is a :class:`Table`: a display frame of strings (rows = methods, columns = datasets,
pairs or measures), a boolean mask of the best value per column (shown in bold), notes (why a
method has no value: ``skipped``/``failed`` with the reason), and ``data``, the tidy numbers that
go to CSV. One family of tables per module: :mod:`.grid` (method × matcher), :mod:`.auc` (Table 1 and per pair), :mod:`.retrieval`,
:mod:`.cost`, :mod:`.stages` (where a run's time went), :mod:`.paired` (paired differences), :mod:`.training` (diagnostics); the shared
formatting and aggregation in :mod:`.common`.
"""
from __future__ import annotations

from vprbench.report.paper import PaperTable
from vprbench.report.tables.auc import mean_auc_table, pair_auc_table
from vprbench.report.tables.common import MEASURES, Table, fmt_quantity, status_notes, undefined_notes, warning_notes
from vprbench.report.tables.cost import cost_table
from vprbench.report.tables.grid import grid_tables
from vprbench.report.tables.paired import paired_table, paired_tables
from vprbench.report.tables.retrieval import retrieval_table
from vprbench.report.tables.stages import stage_table, stage_tables
from vprbench.report.tables.training import DIAGNOSTIC_COLUMNS, diagnostics_table
from vprbench.store.run_reader import RunSet


def all_tables(rs: RunSet, paper: PaperTable | None = None, against: tuple[str, ...] = ("seqslam-sad",)) -> list[Table]:
    """Every table of the report, in page order (``against``: the methods every other one is paired with)."""
    matchers = [m.name for m in rs.matchers if m.name in set(rs.metrics["matcher"])]
    matchers += sorted(set(rs.metrics["matcher"]) - set(matchers))
    tables = grid_tables(rs)  # the method × matcher grid first (issue 26 item 3)
    tables += [mean_auc_table(rs, m, paper) for m in matchers or ["seqslam"]]
    tables += [t for m in matchers for t in paired_tables(rs, m, against)]
    for d in rs.dataset_order:
        tables += [pair_auc_table(rs, d, m) for m in matchers]
    tables += [retrieval_table(rs, m) for m in matchers]
    tables.append(cost_table(rs))
    tables += stage_tables(rs)  # where each run's time went, beside what each method costs
    diag = diagnostics_table(rs)
    if diag is not None:
        tables.append(diag)
    return tables


__all__ = ["DIAGNOSTIC_COLUMNS", "MEASURES", "Table", "all_tables", "cost_table", "diagnostics_table", "fmt_quantity", "grid_tables",
           "mean_auc_table", "pair_auc_table", "paired_table", "paired_tables", "retrieval_table", "stage_table", "stage_tables", "status_notes",
           "undefined_notes", "warning_notes"]
