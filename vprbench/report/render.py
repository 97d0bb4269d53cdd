"""Render a :class:`~vprbench.report.tables.Table` as Markdown, LaTeX (booktabs), HTML or CSV.

Markdown is written here (pandas' ``to_markdown`` needs ``tabulate``, which vprbench does not
depend on); LaTeX goes through pandas' ``Styler.to_latex`` (``jinja2``) with booktabs rules; the
CSV is the table's tidy ``data`` (numbers, not display strings).
"""
from __future__ import annotations

import html
from pathlib import Path

import pandas as pd

from vprbench.report.tables import Table
from vprbench.store.atomic import atomic_write_text


def md_text(text: object) -> str:
    """``text`` for Markdown: HTML characters escaped (``<img onerror=…>`` in a condition's folder
    name stays text, since Markdown viewers render raw HTML), ``](`` escaped (no inline link or
    image), ``|`` escaped (no extra table cells), one line."""
    out = html.escape(str(text), quote=False).replace("|", "\\|").replace("](", "]\\(")
    return out.replace("\r", " ").replace("\n", " ")


_md_cell = md_text


def to_markdown(table: Table, *, heading: str = "###") -> str:
    """GitHub Markdown: a heading, the table (best per column in bold), the notes as a list."""
    display = table.display
    header = [display.index.name or "method", *map(str, display.columns)]  # the row labels' heading
    lines = [f"{heading} {md_text(table.title)}", "",
             "| " + " | ".join(map(_md_cell, header)) + " |",
             "|" + "|".join([":---"] + ["---:"] * len(display.columns)) + "|"]
    for label, row in display.iterrows():
        cells = [f"**{_md_cell(v)}**" if table.best.at[label, col] else _md_cell(v)
                 for col, v in row.items()]
        lines.append("| " + " | ".join([_md_cell(label), *cells]) + " |")
    if table.notes:
        lines.append("")
        lines += [f"- {_md_cell(n)}" for n in table.notes]
    return "\n".join(lines) + "\n"


LATEX_SYMBOLS = {"±": r"$\pm$", "Δ": r"$\Delta$", "→": r"$\to$", "×": r"$\times$", "—": "---",
                 "−": "$-$"}


def to_latex(table: Table) -> str:
    """A booktabs ``tabular`` (``\\toprule``/``\\midrule``/``\\bottomrule``), best in bold.

    Notes follow the tabular as ``%`` comments so the snippet stays a drop-in table body.
    """
    display = table.display
    styler = display.style.format(escape="latex").format_index(escape="latex", axis=0)
    styler = styler.format_index(escape="latex", axis=1)
    styler = styler.apply(lambda _: table.best.replace({True: "textbf:--rwrap;", False: ""}),
                          axis=None)
    body = styler.to_latex(hrules=True, column_format="l" + "r" * len(display.columns))
    for char, tex in LATEX_SYMBOLS.items():
        body = body.replace(char, tex)
    notes = "".join(f"% {n}\n" for n in [table.title, *table.notes])
    return notes + body


def to_html(table: Table) -> str:
    """An HTML ``<table>`` fragment with a caption and the notes below."""
    esc = html.escape
    head = "".join(f"<th>{esc(str(c))}</th>" for c in [table.display.index.name or "method", *table.display.columns])
    rows = []
    for label, row in table.display.iterrows():
        cells = "".join(
            f"<td class=\"{'best' if table.best.at[label, col] else ''}\">{esc(str(v))}</td>"
            for col, v in row.items())
        rows.append(f"<tr><th scope=\"row\">{esc(str(label))}</th>{cells}</tr>")
    notes = "".join(f"<li>{esc(n)}</li>" for n in table.notes)
    return (f"<table id=\"{esc(table.name)}\"><caption>{esc(table.title)}</caption>"
            f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
            + (f"<ul class=\"notes\">{notes}</ul>" if notes else ""))


FORMATS = ("md", "csv", "tex")


def write_table(table: Table, out: Path, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Write ``out/tables/<name>.{md,csv,tex}``; return the paths written."""
    folder = out / "tables"
    written = []
    for fmt in formats:
        path = folder / f"{table.name}.{fmt}"
        if fmt == "md":
            text = to_markdown(table)
        elif fmt == "tex":
            text = to_latex(table)
        elif fmt == "csv":
            text = _formula_safe(_tidy(table.data)).to_csv(index=False)
        else:
            raise ValueError(f"unknown table format {fmt!r}")
        atomic_write_text(path, text)  # a reader never sees half a table
        written.append(path)
    return written


def _tidy(data: pd.DataFrame) -> pd.DataFrame:
    first = [c for c in ("dataset", "method", "method_label", "matcher", "measure") if c in data]
    return data[first + [c for c in data.columns if c not in first]]


#: First characters that make a spreadsheet read a cell as a formula (OWASP's CSV injection list).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def csv_text(value: object) -> object:
    """A text cell that a spreadsheet would run as a formula (``=HYPERLINK(…)``, ``@SUM(…)``), with a
    leading ``'`` so it shows as text; numbers and other text unchanged."""
    if not isinstance(value, str) or not value.startswith(FORMULA_STARTS):
        return value
    try:
        float(value)
        return value  # "-0.5" is a number, not a formula
    except ValueError:
        return "'" + value


def _formula_safe(frame: pd.DataFrame) -> pd.DataFrame:
    text = [c for c in frame.columns if pd.api.types.is_object_dtype(frame[c]) or pd.api.types.is_string_dtype(frame[c])]
    if not text:
        return frame
    frame = frame.copy()
    for c in text:
        frame[c] = frame[c].map(csv_text)
    return frame
