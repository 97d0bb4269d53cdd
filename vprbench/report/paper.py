"""The paper's published numbers (``results/paper/table1.csv``), mapped to vprbench names.

A published value is shown next to a run's value only where the run's dataset and method names
equal the mapped names in the CSV (``gtav``/``nordland``; ``mdfl``, ``seqslam-sad``, ``vgg16``,
``bigan``). Every other dataset gets no paper column and a note saying so: no number is ever
presented as the paper's unless the paper printed it.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..errors import VprbenchError

#: The committed copy of the paper's Table 1 (repository root ``results/paper/``).
DEFAULT_PAPER_CSV = Path(__file__).resolve().parents[2] / "results" / "paper" / "table1.csv"
COLUMNS = ("dataset", "method", "paper_dataset", "paper_method", "measure", "matcher", "value",
           "source", "location")


class PaperDataError(VprbenchError):
    """The paper reference table is missing or malformed."""


@dataclass
class PaperTable:
    """Published mean AUC values (one row per dataset × method), see :func:`load_paper`."""

    rows: pd.DataFrame
    path: Path

    def has_dataset(self, dataset: str) -> bool:
        return bool((self.rows["dataset"] == dataset).any())

    def _row(self, dataset: str, method: str):
        hit = self.rows[(self.rows["dataset"] == dataset) & (self.rows["method"] == method)]
        return None if hit.empty else hit.iloc[0]

    def value(self, dataset: str, method: str) -> float | None:
        """The published value for a vprbench dataset/method name, or ``None``."""
        row = self._row(dataset, method)
        return None if row is None else float(row["value"])

    def source(self, dataset: str, method: str) -> str:
        row = self._row(dataset, method)
        if row is None:
            return ""
        return (f"{row['source']}, {row['location']}: {row['paper_method']} on "
                f"{row['paper_dataset']}")

    def notes(self, datasets: list[str]) -> list[str]:
        """What the paper columns are, and which datasets have none."""
        with_paper = [d for d in datasets if self.has_dataset(d)]
        notes = []
        if with_paper:
            first = self.rows.iloc[0]
            names = ", ".join(f"{r.paper_method} → {r.method}" for r in
                              self.rows.drop_duplicates("method").itertuples())
            notes.append(f"'paper' columns: {first['source']}, {first['location']} "
                         f"({names}); values as published, on the paper's own data and "
                         f"trained models. Δ = ours − paper. Source file: {self.path.name}.")
        published = ", ".join(sorted(self.rows["dataset"].unique()))
        for d in datasets:
            if d not in with_paper:
                notes.append(f"{d}: no paper column — the paper publishes values only for "
                             f"{published}.")
        return notes


def load_paper(path: str | Path | None = None) -> PaperTable:
    """Read and validate the paper table (default :data:`DEFAULT_PAPER_CSV`)."""
    path = Path(path) if path is not None else DEFAULT_PAPER_CSV
    if not path.is_file():
        raise PaperDataError(f"paper reference table {path} not found; it is committed as "
                             "results/paper/table1.csv in the vprbench repository "
                             "(pass --paper-file PATH to use another copy)")
    rows = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in rows.columns]
    if missing:
        raise PaperDataError(f"{path} lacks column(s) {', '.join(missing)}")
    if rows.duplicated(["dataset", "method"]).any():
        raise PaperDataError(f"{path} has more than one row for a dataset × method")
    rows["value"] = pd.to_numeric(rows["value"], errors="raise")
    return PaperTable(rows, path)
