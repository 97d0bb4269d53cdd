"""``report.html``: one self-contained page (figures as base64 PNG, inline CSS, no scripts or
network), with every table, every figure and each run's config and provenance (``run.json``).
"""
from __future__ import annotations

import base64
import html
import json
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from vprbench.store.run_reader import RunSet
from vprbench.report.render import to_html
from vprbench.store.atomic import atomic_write_text
from vprbench.report.tables import Table
from vprbench.report.tables.not_run import NOT_RUN_TITLE, not_run_lines
from vprbench.report.tables.grid import GRID_FIGURES, GRID_TABLES

if TYPE_CHECKING:  # matplotlib loads only where figures are drawn (``--no-figures`` draws none)
    from vprbench.report.figures import Figure

CSS = """
body { font: 14px/1.45 system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em;
       color: #222; }
h1 { font-size: 1.5em; } h2 { margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1em 0 .3em; font-variant-numeric: tabular-nums; }
caption { text-align: left; font-weight: 600; padding-bottom: .3em; white-space: nowrap; }
th, td { padding: .25em .7em; border-bottom: 1px solid #e4e4e4; }
thead th { border-bottom: 2px solid #444; } td { text-align: right; }
tbody th { text-align: left; font-weight: normal; } td.best { font-weight: 700; }
ul.notes { font-size: .9em; color: #555; margin-top: 0; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; height: auto; }
figcaption { font-size: .9em; color: #444; }
pre { background: #f6f6f6; padding: .8em; overflow-x: auto; font-size: 12px; }
#protocol td { text-align: left; }
.warn { background: #fff3cd; border: 1px solid #e0c36c; padding: .6em 1em; }
"""


def _img(figure: Figure) -> str:
    data = base64.b64encode(figure.png.read_bytes()).decode("ascii")
    esc = html.escape
    return (f"<figure id=\"{esc(figure.name)}\"><img alt=\"{esc(figure.title)}\" "
            f"src=\"data:image/png;base64,{data}\"><figcaption><b>{esc(figure.title)}.</b> "
            f"{esc(figure.caption)}</figcaption></figure>")


def _provenance(rs: RunSet) -> str:
    esc = html.escape
    parts = []
    for run in rs.runs:
        rec = run.record
        summary = [("run id", run.run_id), ("folder", str(run.path)),
                   ("status", rec.get("status")), ("created", rec.get("created")),
                   ("finished", rec.get("finished")), ("command", rec.get("command")),
                   ("seed", rec.get("seed")), ("git commit", rec.get("git_commit")),
                   ("machine", json.dumps(rec.get("machine"), ensure_ascii=False)),
                   ("versions", json.dumps(rec.get("versions"), ensure_ascii=False)),
                   ("total seconds", (rec.get("timings") or {}).get("total_seconds"))]
        rows = "".join(f"<tr><th scope=\"row\">{esc(k)}</th><td style=\"text-align:left\">"
                       f"{esc(str(v))}</td></tr>" for k, v in summary)
        blocks = "".join(
            f"<details><summary>{esc(key)}</summary><pre>"
            f"{esc(json.dumps(rec.get(key), indent=2, ensure_ascii=False))}</pre></details>"
            for key in ("config", "datasets", "methods", "timings"))
        parts.append(f"<h3>Run {esc(run.run_id)}</h3><table>{rows}</table>{blocks}")
    return "".join(parts)


def _warnings(rs: RunSet) -> list[str]:
    out = []
    for run in rs.runs:
        if run.record.get("fixture"):
            out.append(f"Run {run.run_id} is a TEST FIXTURE with made-up values, not results.")
        if run.record.get("status") != "complete":
            out.append(f"Run {run.run_id} is {run.record.get('status')!r}: some cells are "
                       "missing; resume it with `vprbench run --run-id " + run.run_id + "`.")
    return out + rs.notes


def write_html(rs: RunSet, tables: list[Table], figures: list[Figure], out: Path) -> Path:
    """Write ``out/report.html`` and return its path."""
    esc = html.escape
    table1 = [t for t in tables if t.name.startswith("table1_")]
    card = [t for t in tables if t.name == "protocol"]
    skipped = not_run_lines(rs)
    grid, grid_figs = [t for t in tables if t.name in GRID_TABLES], [f for f in figures if f.name in GRID_FIGURES]
    others, figures = [t for t in tables if t not in table1 + grid + card], [f for f in figures if f not in grid_figs]
    warn = "".join(f"<p class=\"warn\">{esc(w)}</p>" for w in _warnings(rs))
    generated = datetime.now(timezone.utc).isoformat(timespec="seconds")
    body = [
        f"<h1>vprbench report — {esc(', '.join(rs.run_ids))}</h1>",
        f"<p>Generated {esc(generated)} from the files of the run folder(s) below; nothing was "
        "recomputed. Bold: best value per column.</p>", warn,
        *(["<h2>Protocol</h2>", *map(to_html, card)] if card else []),
        "<h2>Method × matcher grid</h2>" if grid else "", *map(to_html, grid), *map(_img, grid_figs),
        "<h2>Mean AUC (paper Table 1)</h2>", *map(to_html, table1),
        "<h2>Figures</h2>" if figures else "", *map(_img, figures),
        "<h2>Tables</h2>", *map(to_html, others),
        "<h2>Runs: configuration and provenance</h2>", _provenance(rs),
        *([f"<h2>{NOT_RUN_TITLE}</h2><ul>", *(f"<li>{esc(line)}</li>" for line in skipped), "</ul>"] if skipped else []),
    ]
    page = ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>vprbench report {esc(', '.join(rs.run_ids))}</title>"
            f"<style>{CSS}</style></head><body>{''.join(body)}</body></html>\n")
    path = out / "report.html"
    atomic_write_text(path, page)
    return path
