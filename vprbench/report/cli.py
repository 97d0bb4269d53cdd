"""``vprbench report``: arguments and entry point (wired into ``vprbench/cli.py``).

Reads one or more run folders, prints the Table-1-style Markdown table, writes the tables
(``tables/*.md|csv|tex``), figures (``figures/*.png|pdf``), ``report.md`` and ``report.html``,
and prints the files written. Reads files only; never recomputes descriptors or matches.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import VprbenchError
from .load import RunSet, load_runs
from .paper import load_paper
from .render import FORMATS, to_markdown, write_table
from .tables import all_tables

OUTPUT_FORMATS = (*FORMATS, "html")
FIGURE_FORMATS = ("png", "pdf")


class ReportOutputError(VprbenchError):
    """The report's output folder cannot be written."""


def _csv_choices(choices: tuple[str, ...]):
    def parse(text: str) -> tuple[str, ...]:
        items = tuple(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
        bad = [s for s in items if s not in choices]
        if bad or not items:
            raise argparse.ArgumentTypeError(
                f"{text!r}: choose a comma-separated subset of {','.join(choices)}")
        return items
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``vprbench report``'s arguments to ``parser``."""
    parser.add_argument("runs", nargs="*", metavar="RUN",
                        help="run folders or run ids under --results (default: the newest run); "
                             "several runs are merged: mean ± std (n) where a method repeats")
    parser.add_argument("--results", default="results", metavar="DIR",
                        help="folder holding run folders (default: results)")
    parser.add_argument("--out", metavar="DIR",
                        help="output folder (default: the run folder; for several runs "
                             "<results>/report-<id>_<id>…)")
    parser.add_argument("--paper", action="store_true",
                        help="put the paper's published Table 1 beside the run's values "
                             "(datasets named gtav/nordland only)")
    parser.add_argument("--paper-file", metavar="CSV",
                        help="paper reference table (default: the copy shipped with vprbench)")
    parser.add_argument("--format", type=_csv_choices(OUTPUT_FORMATS),
                        default=OUTPUT_FORMATS, metavar=",".join(OUTPUT_FORMATS),
                        help="outputs to write, comma-separated (default: all)")
    parser.add_argument("--no-figures", action="store_true", help="write tables only")
    parser.add_argument("--figure-format", type=_csv_choices(FIGURE_FORMATS),
                        default=FIGURE_FORMATS, metavar="png,pdf",
                        help="figure files (default: png,pdf; PNG is always written: the "
                             "pages embed or link it)")
    parser.add_argument("--figure-matchers", type=_csv_choices(("seqslam", "single")),
                        default=("seqslam",), metavar="seqslam,single",
                        help="matchers to draw PR/AUC figures for (default: seqslam, as the paper)")
    parser.add_argument("--separate-runs", action="store_true",
                        help="with several runs, show each run's methods apart (method@run-id) "
                             "instead of mean ± std")
    parser.add_argument("--allow-partial", action="store_true",
                        help="report a run whose status is 'partial' (interrupted) as it is")


def default_out(rs: RunSet, results: str | Path) -> Path:
    if len(rs.runs) == 1:
        return rs.runs[0].path
    return Path(results) / ("report-" + "_".join(rs.run_ids))


def _report_md(tables, figures, rs: RunSet, out: Path) -> str:
    lines = [f"# vprbench report — {', '.join(rs.run_ids)}", "",
             "Tables and figures from the run folder(s); nothing was recomputed. "
             "Bold: best value per column.", ""]
    for run in rs.runs:
        if run.record.get("fixture"):
            lines += [f"> Run {run.run_id} is a TEST FIXTURE with made-up values.", ""]
        if run.record.get("status") != "complete":
            lines += [f"> Run {run.run_id} is {run.record.get('status')!r} (incomplete).", ""]
    lines += [f"> {n}" for n in rs.notes] + ([""] if rs.notes else [])
    for table in tables:
        lines += [to_markdown(table, heading="##"), ""]
    for fig in figures:
        lines += [f"## {fig.title}", "", f"![{fig.title}]({fig.png.relative_to(out).as_posix()})",
                  "", fig.caption, ""]
    return "\n".join(lines)


def _clear_previous(out: Path) -> None:
    """Remove an earlier report's tables and figures so none goes stale (the report owns
    ``tables/`` and ``figures/``; the runner never writes there)."""
    for folder, suffixes in (("tables", FORMATS), ("figures", FIGURE_FORMATS)):
        for path in (out / folder).glob("*"):
            if path.is_file() and path.suffix[1:] in suffixes:
                path.unlink()


def generate(args: argparse.Namespace) -> tuple[RunSet, list, list[Path]]:
    """Build and write the report; return the runs, tables and the files written."""
    rs = load_runs(args.runs, args.results, allow_partial=args.allow_partial,
                   separate=args.separate_runs)
    paper = load_paper(args.paper_file) if args.paper or args.paper_file else None
    out = Path(args.out) if args.out else default_out(rs, args.results)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportOutputError(f"cannot create the report folder {out}: {exc}; pass --out DIR") from None
    _clear_previous(out)
    tables = all_tables(rs, paper)
    written: list[Path] = []
    table_formats = tuple(f for f in args.format if f in FORMATS)
    for table in tables:
        written += write_table(table, out, table_formats)
    figures = []
    if not args.no_figures:
        from .figures import all_figures  # matplotlib loads only when figures are wanted

        present = set(rs.metrics["matcher"])
        matchers = [m for m in args.figure_matchers if m in present]
        formats = tuple(dict.fromkeys(["png", *args.figure_format]))  # pages embed/link PNGs
        figures = all_figures(rs, out, matchers, formats)
        written += [p for fig in figures for p in fig.paths]
    if "md" in args.format:
        path = out / "report.md"
        path.write_text(_report_md(tables, figures, rs, out), encoding="utf-8")
        written.append(path)
    if "html" in args.format:
        from .html import write_html

        written.append(write_html(rs, tables, figures, out))
    return rs, tables, written


def main(args: argparse.Namespace) -> int:
    """Entry point of ``vprbench report``: print Table 1 (Markdown), write files, list them."""
    start = time.perf_counter()
    rs, tables, written = generate(args)
    table1 = next(t for t in tables if t.name.startswith("table1_"))
    print(to_markdown(table1))
    for note in rs.notes:
        print(f"note: {note}")
    print(f"wrote {len(written)} files in {time.perf_counter() - start:.1f} s:")
    for path in written:
        print(f"  {path}")
    return 0
