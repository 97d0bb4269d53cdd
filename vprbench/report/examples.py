"""Qualitative figures: for each dataset one figure holding, per cell (method × condition pair), a strip
of example queries with the reference each matcher chose — the most confident false positives first,
then the most confident correct matches — so a reader sees the failure modes behind a number.

Reads the cell's ``predictions/…csv`` (:func:`vprbench.store.run_format.predictions_path`) and the
thumbnails the run stored of the frames shown (``examples/``, :mod:`vprbench.store.thumbnails`): run
files only, so a run folder moved to a machine without its datasets keeps its figures. A dataset whose
thumbnails are missing (a run folder written before runs stored them) gets one note line instead.

Colours: green border = correct, red = wrong, grey = a "don't care" (soft ground-truth) match; a
query without any true match says so, since every match of it is a false positive.
"""
from __future__ import annotations

import unicodedata
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from vprbench.store.atomic import atomic_write
from vprbench.store.run_format import PREDICTION_COLUMNS, predictions_path, safe_name
from vprbench.report.figures.common import DPI, Figure
from vprbench.store.run_reader import Run, RunSet
from vprbench.store.thumbnails import N_EXAMPLES, THUMB, pick_examples, read_thumbnails

__all__ = ["all_example_figures", "dataset_example_figure", "pick_examples"]

#: Border width in pixels, and its colours.
BORDER = 4
COLORS = {"correct": (44, 160, 44), "wrong": (214, 39, 40), "soft": (150, 150, 150)}


def _bordered(img: np.ndarray, color: tuple[int, int, int] | None) -> np.ndarray:
    out = np.full((img.shape[0] + 2 * BORDER, img.shape[1] + 2 * BORDER, 3), 255, np.uint8)
    if color is not None:
        out[:] = color
    out[BORDER:-BORDER, BORDER:-BORDER] = img
    return out


def _cell_blocks(run: Run, dataset: str, method: str, ref: str, query: str, matchers: list[str], n: int,
                 seed: str) -> list[tuple[str, pd.DataFrame]]:
    """``(matcher, picked queries)`` of one cell's predictions file, per matcher with any to show."""
    path = predictions_path(run.path, dataset, method, ref, query, seed)
    if not path.is_file():
        return []
    pred = pd.read_csv(path, keep_default_na=True)
    if list(pred.columns) != PREDICTION_COLUMNS:
        return []
    blocks = []
    for matcher in matchers:
        picked = pick_examples(pred[pred["matcher"] == matcher], n)
        if len(picked):
            blocks.append((matcher, picked))
    return blocks


def dataset_example_figure(run: Run, dataset: str, cells: list[dict[str, Any]], out: Path, formats: tuple[str, ...],
                           name_suffix: str = "", n: int = N_EXAMPLES) -> Figure | None | str:
    """Every cell of one dataset in one figure: per cell (method × condition pair) and matcher, a
    heading, a row of queries and below it the reference each was matched to (a learned method:
    the model of its first seed). One figure per dataset, not one per cell: a page to scroll, and
    one drawing and one file instead of dozens. ``None``: nothing to show; a string: why the
    figure cannot be drawn (thumbnails missing from the run folder)."""
    blocks = []  # (heading, picked, query thumbnails, reference thumbnails)
    for cell in cells:
        for matcher, picked in _cell_blocks(run, dataset, cell["method"], cell["ref"], cell["query"],
                                            cell["matchers"], n, cell["seed"]):
            heading = (f"{cell['label']} | {cell['pair']} ({cell['ref']} -> {cell['query']}) | "
                       f"{run.matcher_title(matcher)}")
            queries = read_thumbnails(run.path, dataset, cell["query"], picked["query"].to_numpy())
            refs = read_thumbnails(run.path, dataset, cell["ref"], picked["best_ref"].to_numpy())
            if queries is None or refs is None:
                return "the run folder lacks its thumbnails (examples/; runs store them since 2026-12: rerun to get them)"
            blocks.append((heading, picked, queries, refs))
    if not blocks:
        return None
    w, h = THUMB[0] + 2 * BORDER, THUMB[1] + 2 * BORDER
    gap, head, top_margin = 16, 16, 22  # white under each row for its captions, above a block for its heading
    block_h = head + 2 * (h + gap)
    canvas = np.full((top_margin + len(blocks) * block_h, n * w, 3), 255, np.uint8)
    title = f"Examples: {dataset}"
    _text(canvas, title, canvas.shape[1] / 2, 6, (0, 0, 0), 0.45, center=True)
    for b, (heading, picked, queries, refs) in enumerate(blocks):
        top = top_margin + b * block_h + head
        _text(canvas, heading, 3, top - head + 3, (0, 0, 0), 0.38)
        for k, row in enumerate(picked.itertuples()):
            verdict = "correct" if row.correct else "wrong"
            canvas[top:top + h, k * w:(k + 1) * w] = _bordered(queries[k], None)
            canvas[top + h + gap:top + 2 * h + gap, k * w:(k + 1) * w] = _bordered(refs[k], COLORS[verdict])
            _text(canvas, f"q{row.query} | {row.confidence:.2f}", k * w + w / 2, top + h + 3, (0, 0, 0), 0.33,
                  center=True)
            note = "no true match" if not row.has_match else verdict
            _text(canvas, f"r{row.best_ref} | {note}", k * w + w / 2, top + 2 * h + gap + 3,
                  COLORS["correct" if row.correct else "wrong"], 0.33, center=True)
    fig_name = f"examples_{safe_name(dataset)}{name_suffix}"
    caption = (f"Per method, condition pair and matcher: top row, the query (index | confidence); bottom row, the "
               f"reference it was matched to, border green if correct, red if wrong; the most confident false "
               f"positives first, then the most confident correct matches (at most {n}). \"no true match\": the "
               "query has no true reference, so any match is a false positive.")
    return Figure(fig_name, title, caption, _save_picture(canvas, out, fig_name, formats))


def _ascii(text: str) -> str:
    """``text`` in the characters OpenCV's font has (``→`` as ``->``, accents dropped)."""
    text = text.replace("→", "->").replace("·", "|").replace("−", "-").replace("×", "x")
    return unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")


def _text(canvas: np.ndarray, text: str, x: float, y: float, color: tuple[int, int, int], scale: float,
          center: bool = False) -> None:
    """Draw ``text`` with its top at pixel row ``y`` (left edge, or centre, at ``x``) into ``canvas``."""
    text = _ascii(text)
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x0 = int(round(x - tw / 2)) if center else int(round(x))
    cv2.putText(canvas, text, (max(x0, 1), int(round(y)) + th), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1,
                cv2.LINE_AA)


def _save_picture(canvas: np.ndarray, out: Path, name: str, formats: tuple[str, ...]) -> list[Path]:
    """``canvas`` (RGB uint8) as ``figures/<name>.png`` (OpenCV: one encode, no drawing library),
    and as PDF where asked (the picture on a page of its size)."""
    folder = out / "figures"
    paths = []
    for fmt in formats:
        path = folder / f"{name}.{fmt}"
        with atomic_write(path) as fh:  # a page never links half a picture
            if fmt == "png":
                ok, data = cv2.imencode(".png", cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
                fh.write(data.tobytes())
            else:
                from matplotlib.figure import Figure as MplFigure

                fig = MplFigure(figsize=(canvas.shape[1] / DPI, canvas.shape[0] / DPI), dpi=DPI)
                fig.figimage(canvas, xo=0, yo=0, origin="upper")
                fig.savefig(fh, format="pdf", dpi=DPI)
        paths.append(path)
    return paths


def all_example_figures(rs: RunSet, out: Path, matchers: list[str], formats: tuple[str, ...],
                        n: int = N_EXAMPLES) -> tuple[list[Figure], list[str]]:
    """Every cell's example strip (runs with predictions files only) and the notes on datasets
    whose thumbnails the run folder lacks (one line each). At most :data:`N_EXAMPLES` queries per
    cell and matcher: the thumbnails a run stores."""
    figures, notes = [], []
    if n > N_EXAMPLES:
        notes.append(f"example figures show at most {N_EXAMPLES} queries per cell and matcher (the thumbnails a run "
                     f"stores), not {n}")
        n = N_EXAMPLES
    several = len(rs.runs) > 1
    for run in rs.runs:
        metrics = run.metrics
        if metrics.empty or not (run.path / "predictions").is_dir():
            continue
        for dataset in dict.fromkeys(metrics["dataset"]):
            rows = metrics[metrics["dataset"] == dataset]
            picked = rows[["method", "method_label", "seed", "ref_condition", "query_condition", "pair"]].drop_duplicates(
                ["method", "ref_condition", "query_condition"])  # one seed per learned method: its first
            cells = []
            for cell in picked.itertuples():
                ok = rows[(rows["method"] == cell.method) & (rows["ref_condition"] == cell.ref_condition)
                          & (rows["query_condition"] == cell.query_condition) & (rows["status"] == "ok")]
                usable = [m for m in matchers if m in set(ok["matcher"])] or list(dict.fromkeys(ok["matcher"]))
                cells.append({"method": cell.method, "label": cell.method_label, "ref": cell.ref_condition,
                              "query": cell.query_condition, "pair": cell.pair, "matchers": usable,
                              "seed": str(cell.seed)})
            fig = dataset_example_figure(run, dataset, cells, out, formats,
                                         f"_{safe_name(run.run_id)}" if several else "", n)
            if isinstance(fig, str):
                notes.append(f"example figures for {dataset} ({run.run_id}) skipped: {fig}")
            elif fig is not None:
                figures.append(fig)
    return figures, notes
