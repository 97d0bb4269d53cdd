"""``vprbench report``: arguments and entry point (wired into ``vprbench/cli.py``).

Reads one or more run folders, prints the Table-1-style Markdown table, writes the tables
(``tables/*.md|csv|tex``), figures (``figures/*.png|pdf``), ``report.md`` and ``report.html``,
and prints the files written. Reads files only; never recomputes descriptors or matches.
"""
from __future__ import annotations

import argparse
import gc
import time
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote

from vprbench.store.atomic import atomic_write_text, derived_files, written_elsewhere

from vprbench.errors import VprbenchError
from vprbench.stages import recording, stage
from vprbench.worker_processes import cpus_available
from vprbench.store.protocol import PROTOCOL_CSV
from vprbench.store.run_reader import RunSet, load_runs
from vprbench.report.figure_pool import FigurePool
from vprbench.report.paper import load_paper
from vprbench.report.render import FORMATS, md_text, to_markdown, write_table
from vprbench.report.tables import all_tables
from vprbench.report.tables.not_run import NOT_RUN_TITLE, not_run_lines
from vprbench.report.tables.protocol import protocol_table
from vprbench.report.tables.tolerance import tolerance_table
from vprbench.report.tables.grid import GRID_FIGURES, GRID_TABLES

OUTPUT_FORMATS = (*FORMATS, "html")
FIGURE_FORMATS = ("png", "pdf")
#: Figure files by default: the plots of results (PR curves, AUC per pair, recall@N, speed and size)
#: as PNG and PDF, for papers; the diagnostic pictures (training logs, swap and reconstruction
#: images, example strips) as PNG only — as PDF they are large and slow to write, and seldom printed.
PLOT_FORMATS = ("png", "pdf")
DIAGNOSTIC_FORMATS = ("png",)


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


def _method_list(text: str) -> tuple[str, ...]:
    items = tuple(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    if not items:
        raise argparse.ArgumentTypeError(f"{text!r}: give one or more method names, comma-separated")
    return items


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number, 0 or more")
    return value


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
                        help="put published numbers beside the run's: the MDFL paper's Table 1 (datasets named "
                             "gtav/nordland) and the pretrained baselines' published recall@1/5 (datasets named as in "
                             "`vprbench datasets list`, e.g. pitts30k, msls-val, sped)")
    parser.add_argument("--paper-file", metavar="CSV",
                        help="paper reference table (default: the copy shipped with vprbench)")
    parser.add_argument("--format", type=_csv_choices(OUTPUT_FORMATS),
                        default=OUTPUT_FORMATS, metavar=",".join(OUTPUT_FORMATS),
                        help="outputs to write, comma-separated (default: all)")
    parser.add_argument("--no-figures", action="store_true", help="write tables only")
    parser.add_argument("--figure-format", type=_csv_choices(FIGURE_FORMATS),
                        default=None, metavar="png,pdf",
                        help="figure files (default: png,pdf for the plots of results, png for the training logs, "
                             "training images and example strips, which as PDF are large and slow; naming formats "
                             "applies them to every figure, e.g. png,pdf; PNG is always written: the pages embed it)")
    parser.add_argument("--figure-matchers", type=_csv_choices(("seqslam", "single")),
                        default=("seqslam",), metavar="seqslam,single",
                        help="matchers to draw PR/AUC figures for (default: seqslam, as the paper)")
    parser.add_argument("--examples", type=_count, default=8, metavar="N",
                        help="example queries per cell in the qualitative figures (most confident false "
                             "positives first; default 8, the most a run stores thumbnails of; 0: none)")
    parser.add_argument("--against", type=_method_list, default=("seqslam-sad",), metavar="METHOD[,METHOD…]",
                        help="paired-difference tables of every method minus each of these (default seqslam-sad; "
                             "e.g. seqslam-sad,mdfl); variants are always paired with their base method")
    parser.add_argument("--jobs", type=_count, default=0, metavar="N",
                        help="processes drawing the figures while the tables are built (default 0: the CPU count; "
                             "1: everything in this process); the same files for every N")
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
    """``report.md``: every name in it is text (:func:`~vprbench.report.render.md_text`), never HTML."""
    lines = [f"# vprbench report — {md_text(', '.join(rs.run_ids))}", "",
             "Tables and figures from the run folder(s); nothing was recomputed. "
             "Bold: best value per column.", ""]
    for run in rs.runs:
        if run.record.get("fixture"):
            lines += [f"> Run {md_text(run.run_id)} is a TEST FIXTURE with made-up values.", ""]
        if run.record.get("status") != "complete":
            lines += [f"> Run {md_text(run.run_id)} is {md_text(repr(run.record.get('status')))} (incomplete).", ""]
    lines += [f"> {md_text(n)}" for n in rs.notes] + ([""] if rs.notes else [])
    grid_figs = [f for f in figures if f.name in GRID_FIGURES]
    for i, table in enumerate(tables):
        lines += [to_markdown(table, heading="##"), ""]
        if table.name in GRID_TABLES and not (i + 1 < len(tables) and tables[i + 1].name in GRID_TABLES):
            lines += [line for fig in grid_figs for line in _md_figure(fig, out)]  # heat maps beside the grid
    for fig in [f for f in figures if f not in grid_figs]:
        lines += _md_figure(fig, out)
    skipped = not_run_lines(rs)  # what did not run, once, at the end
    lines += [f"## {NOT_RUN_TITLE}", "", *(f"- {md_text(line)}" for line in skipped), ""] if skipped else []
    return "\n".join(lines)


def _md_figure(fig, out: Path) -> list[str]:
    target = quote(fig.png.relative_to(out).as_posix())
    return [f"## {md_text(fig.title)}", "", f"![{md_text(fig.title)}]({target})", "", md_text(fig.caption), ""]


def _clear_previous(out: Path, written: list[Path]) -> None:
    """Remove an earlier report's tables and figures that this one did not write again, so none goes
    stale (the report owns ``tables/`` and ``figures/``; the runner writes only ``tables/protocol.csv``
    there, which stays). Called after the new files are in place: until then a reader, or a crash,
    finds the old file or the new one (docs/architecture.md invariant 9)."""
    kept = {(p.parent.name, p.name) for p in written}
    for folder, suffixes in (("tables", FORMATS), ("figures", FIGURE_FORMATS)):
        for path in (out / folder).glob("*"):
            if (path.is_file() and path.suffix[1:] in suffixes and path.relative_to(out) != PROTOCOL_CSV
                    and (folder, path.name) not in kept):
                path.unlink()


#: Container allocations between the garbage collector's youngest-generation passes while a report is
#: written (Python's default: 700). Drawing allocates artists by the hundred thousand, nearly all
#: alive until their figure is saved: at 700, the collector's passes were a tenth of a report's CPU.
REPORT_GC_THRESHOLD = 10_000


@contextmanager
def _fewer_collections():
    """While the report is written: the objects alive before it (modules, the run's tables) left out
    of the collector's passes (``gc.freeze``), and the youngest generation collected less often.
    Both are undone at the end; what is collected is unchanged, only when (no output depends on it)."""
    threshold = gc.get_threshold()
    ours = gc.get_freeze_count() == 0  # a caller's own frozen objects stay frozen (unfreeze takes all)
    if ours:
        gc.freeze()
    gc.set_threshold(max(threshold[0], REPORT_GC_THRESHOLD), *threshold[1:])
    try:
        yield
    finally:
        gc.set_threshold(*threshold)
        if ours:
            gc.unfreeze()


def generate(runs: list[str] | tuple[str, ...] = (), *, results: str | Path = "results", out: str | Path | None = None,
             paper: bool = False, paper_file: str | Path | None = None, formats: tuple[str, ...] = OUTPUT_FORMATS,
             figures: bool = True, figure_formats: tuple[str, ...] | None = None,
             figure_matchers: tuple[str, ...] = ("seqslam",), separate_runs: bool = False,
             allow_partial: bool = False, examples: int = 8,
             against: tuple[str, ...] = ("seqslam-sad",), jobs: int = 1) -> tuple[RunSet, list, list[Path]]:
    """Build and write the report of run folders (the library form of ``vprbench report``).

    Args:
        runs: run folders or run ids under ``results`` (empty: the newest run).
        out: output folder (default: the run folder, or ``<results>/report-<ids>`` for several).
        paper / paper_file: put the paper's Table 1 beside the values (the shipped copy, or a file).
        formats: outputs among ``md, csv, tex, html``; figures / figure_formats / figure_matchers:
            whether, as what, and for which matchers figures are drawn (``figure_formats`` ``None``:
            :data:`PLOT_FORMATS` for the plots, :data:`DIAGNOSTIC_FORMATS` for training logs, images and strips).
        separate_runs: show each run's methods apart instead of mean ± std.
        examples: example queries per cell in the qualitative figures (0: none).
        against: the methods every other method is paired with (paired-difference tables).
        allow_partial: report a run whose status is ``partial``.
        jobs: processes drawing the figures while this one builds the tables (1: this process only,
            the library's default; ``vprbench report``'s is the CPU count); the same files for every value.

    Returns:
        The runs, the tables, and the files written.
    """
    with _fewer_collections():
        rs = load_runs(list(runs), results, allow_partial=allow_partial, separate=separate_runs)
        paper_table = load_paper(paper_file) if paper or paper_file else None
        out = Path(out) if out else default_out(rs, results)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ReportOutputError(f"cannot create the report folder {out}: {exc}; pass --out DIR") from None
        with derived_files():  # every file below is regenerable from the run folder: one fsync per folder
            tables, drawn, written = _write_report(rs, out, paper, paper_table, formats, figures, figure_formats,
                                                   figure_matchers, examples, tuple(against), jobs)
            _clear_previous(out, written)
    return rs, tables, written


def _write_report(rs: RunSet, out: Path, paper: bool, paper_table, formats: tuple[str, ...], figures: bool,
                  figure_formats: tuple[str, ...] | None, figure_matchers: tuple[str, ...], examples: int,
                  against: tuple[str, ...], jobs: int) -> tuple[list, list, list[Path]]:
    """Every table, figure and page of :func:`generate`, written to ``out``: the tables, the figures
    drawn and the files written. The figures are drawn by ``jobs`` processes while this one builds
    the tables (:mod:`vprbench.report.figure_pool`)."""
    written: list[Path] = []
    with FigurePool(rs, jobs if figures else 1) as pool:
        if figures:
            with stage("figures"):  # without workers, each is drawn here as it is submitted
                _submit_figures(pool, out, figure_formats, figure_matchers, examples)
        with stage("tables"):
            tables = all_tables(rs, paper_table, against)
        if paper:
            from vprbench.report.published import load_published, published_table

            beside = published_table(rs, load_published())
            if beside is not None:  # after Table 1, where --paper's other comparison is
                tables.insert(sum(t.name.startswith("table1_") for t in tables), beside)
        tables.insert(0, protocol_table(rs))  # the protocol card comes first
        with stage("tolerance"):
            tolerance = tolerance_table(rs)
        tables += [tolerance] if tolerance is not None else []
        table_formats = tuple(f for f in formats if f in FORMATS)
        with stage("tables"):
            for table in tables:
                written += write_table(table, out, table_formats)
        with stage("figures"):
            if figures and tolerance is not None and not tolerance.data.empty:
                from vprbench.report.figures import method_colors
                from vprbench.report.figures.tolerance import tolerance_figures

                pool.submit(tolerance_figures, tolerance.data, out, method_colors(rs), _plots(figure_formats))
            drawn, notes = _drawn(pool.results())
    written_elsewhere(p for fig in drawn for p in fig.paths)  # the workers' files: fsynced with this block's folders
    rs.notes += notes
    written += [p for fig in drawn for p in fig.paths]
    with stage("pages"):
        if "md" in formats:
            path = out / "report.md"
            atomic_write_text(path, _report_md(tables, drawn, rs, out))
            written.append(path)
        if "html" in formats:
            from vprbench.report.html import write_html

            written.append(write_html(rs, tables, drawn, out))
    return tables, drawn, written


def _plots(figure_formats: tuple[str, ...] | None) -> tuple[str, ...]:
    return tuple(dict.fromkeys(["png", *(figure_formats or PLOT_FORMATS)]))  # pages embed/link PNGs


def _submit_figures(pool: FigurePool, out: Path, figure_formats: tuple[str, ...] | None,
                    figure_matchers: tuple[str, ...], examples: int) -> None:
    """Every figure but the tolerance plots (which wait for their table), and the example strips."""
    from vprbench.report.figures import submit_figures  # matplotlib loads only when figures are wanted

    present = set(pool.rs.metrics["matcher"])
    matchers = [m for m in figure_matchers if m in present]
    pictures = tuple(dict.fromkeys(["png", *(figure_formats or DIAGNOSTIC_FORMATS)]))
    submit_figures(pool, out, matchers, _plots(figure_formats), pictures)
    if examples > 0:
        from vprbench.report.examples import all_example_figures

        pool.submit(all_example_figures, out, matchers, pictures, examples)


def _drawn(results: list) -> tuple[list, list[str]]:
    """The figures of the drawing calls' results, in order, and the example strips' notes."""
    drawn, notes = [], []
    for value in results:
        if isinstance(value, tuple):  # the example strips: (figures, notes)
            value, more = value
            notes += more
        drawn += [f for f in (value if isinstance(value, list) else [value]) if f is not None]
    return drawn, notes


def main(args: argparse.Namespace) -> int:
    """Entry point of ``vprbench report``: print Table 1 (Markdown), write files, list them."""
    start = time.perf_counter()
    with recording("reading") as clock:  # what the report's time went to, printed with the files
        rs, tables, written = generate(
            args.runs, results=args.results, out=args.out, paper=args.paper, paper_file=args.paper_file,
            formats=args.format, figures=not args.no_figures, figure_formats=args.figure_format,
            figure_matchers=args.figure_matchers, separate_runs=args.separate_runs,
            allow_partial=args.allow_partial, examples=args.examples, against=args.against,
            jobs=args.jobs or cpus_available())
    table1 = next(t for t in tables if t.name.startswith("table1_"))
    print(to_markdown(table1))
    for note in rs.notes:
        print(f"note: {note}")
    parts = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in clock.seconds.items() if seconds >= 0.05)
    print(f"wrote {len(written)} files in {time.perf_counter() - start:.1f} s ({parts}):")
    for path in written:
        print(f"  {path}")
    return 0
