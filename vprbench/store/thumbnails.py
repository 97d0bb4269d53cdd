"""The example thumbnails of a run folder: which frames the report's example figures show, written
by the run after each cell is scored, read back by the report (which never opens a dataset:
docs/architecture.md invariant 6).

A cell's predictions (:data:`~vprbench.store.run_format.PREDICTION_COLUMNS`) say which queries its
figure shows (:func:`pick_examples`: the most confident false positives, then the most confident
correct matches, at most :data:`N_EXAMPLES` per matcher) and which reference each was matched to;
those frames are stored once per dataset and condition as small PNGs,
``examples/<dataset>/<condition>/<index>.png`` (:func:`~vprbench.store.run_format.thumbnail_path`),
:data:`THUMB` pixels, RGB, losslessly — the figure drawn from them is the figure drawn from the
dataset's frames.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd

from vprbench.store.atomic import atomic_write
from vprbench.store.run_format import thumbnail_path

#: Thumbnail size (W, H) in pixels, and the examples per cell and matcher a run stores.
THUMB = (96, 64)
N_EXAMPLES = 8
#: A stored thumbnail's largest size on disk (an uncompressed one is under 19 KB).
MAX_BYTES = 1 << 16


def pick_examples(pred: pd.DataFrame, n: int = N_EXAMPLES) -> pd.DataFrame:
    """Up to ``n`` scored queries of one matcher: false positives by confidence (highest first), then
    correct matches by confidence; "don't care" matches are left out (they are neither)."""
    scored = pred[(pred["best_ref"] >= 0) & pred["confidence"].notna() & (pred["soft"] == 0)]
    order = scored.sort_values("confidence", ascending=False, kind="stable")
    wrong, right = order[order["correct"] == 0], order[order["correct"] == 1]
    return pd.concat([wrong, right]).head(n)


def example_frames(pred: pd.DataFrame, ref: str, query: str, n: int = N_EXAMPLES) -> dict[str, list[int]]:
    """``{condition: test-frame indices}`` that the example figure of one cell's predictions shows:
    the picked queries (of ``query``) and the references they were matched to (of ``ref``)."""
    wanted: dict[str, set[int]] = {ref: set(), query: set()}
    for _, rows in pred.groupby("matcher", sort=False):
        picked = pick_examples(rows, n)
        wanted[query].update(int(i) for i in picked["query"])
        wanted[ref].update(int(i) for i in picked["best_ref"])
    return {c: sorted(idx) for c, idx in wanted.items() if idx}


def write_thumbnails(run: Path, dataset: str, condition: str, indices: list[int],
                     frames_at: Callable[[str, np.ndarray, tuple[int, int]], np.ndarray]) -> int:
    """Store the thumbnails of test frames ``indices`` of ``condition`` that the run folder lacks;
    ``frames_at(condition, indices, THUMB)`` gives them as ``(N, H, W, 3)`` RGB uint8. Each PNG is
    written atomically. Returns how many were written."""
    todo = [i for i in indices if not thumbnail_path(run, dataset, condition, i).is_file()]
    if not todo:
        return 0
    for i, img in zip(todo, frames_at(condition, np.array(todo, dtype=np.int64), THUMB)):
        ok, data = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR))
        if not ok:
            raise ValueError(f"thumbnail {i} of {dataset}/{condition}: OpenCV could not encode it as PNG")
        with atomic_write(thumbnail_path(run, dataset, condition, i)) as fh:
            fh.write(data.tobytes())
    return len(todo)


def read_thumbnails(run: Path, dataset: str, condition: str, indices: np.ndarray) -> np.ndarray | None:
    """``(N, H, W, 3)`` RGB uint8 thumbnails of test frames ``indices`` of ``condition`` from the run
    folder ``run`` (H, W = :data:`THUMB` reversed), or ``None`` when one is missing or is not a
    :data:`THUMB` colour PNG (a folder written before runs stored thumbnails, or a damaged file)."""
    out = []
    for i in indices:
        path = thumbnail_path(run, dataset, condition, int(i))
        try:
            if path.stat().st_size > MAX_BYTES:  # not a thumbnail: never decoded
                return None
            data = np.fromfile(path, dtype=np.uint8)
        except OSError:
            return None
        img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if img is None or img.shape != (THUMB[1], THUMB[0], 3):
            return None
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return np.stack(out) if out else np.zeros((0, THUMB[1], THUMB[0], 3), np.uint8)
