"""Frames of one traversal's split at every size a run will ask for, decoded (or rendered) once.

A run's methods want the same frames at different sizes and colour modes (SeqSLAM-SAD 64×32 grey,
MDFL 64×64, EfficientNet 224×224). Loading each size on its own decodes every image file, or
renders every synthetic frame, once per size. Told beforehand which sizes a run will ask for
(:meth:`~vprbench.datasets.base.Dataset.cache_frames`, the runner's frames stage), a dataset loads
each traversal split's source frames once, resizes them to every wanted size that is not yet in
the frame cache and stores those there; :meth:`~vprbench.datasets.base.Dataset.frames` then reads
them from it.

The bytes are those of the one-size path: each planned array is ``resize_frame`` of the same
source frame (then the same grey conversion), exactly as loading that size alone would make it.

:func:`cached_frames_at` serves the report's pictures (a few thumbnails) from a cached copy of a
split, so that drawing them renders or decodes nothing.
"""
from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vprbench.store.atomic import locked
from vprbench.store.cache import load_array, save_array

if TYPE_CHECKING:
    from .base import Dataset

#: ``(width, height)`` and colour mode of one planned frame array.
SizeColor = tuple[tuple[int, int], str]


def load_group(ds: "Dataset", condition: str, split: str, group: list[SizeColor],
               path_of) -> np.ndarray:
    """Frames of ``condition``'s ``split`` at ``group[0]``, with every other planned size of the
    group put in the frame cache on the way (one decode or render of each source frame).

    ``path_of(size, color)`` is the cache file of one size. The entries are locked together (in
    path order, so two runs never wait on each other in a circle); an entry already cached is read,
    not recomputed.
    """
    idx = ds.indices(condition, split)
    paths: dict[SizeColor, Path] = {sc: path_of(*sc) for sc in group}
    with ExitStack() as stack:
        for sc in sorted(group, key=lambda g: str(paths[g])):
            stack.enter_context(locked(paths[sc]))
        found: dict[SizeColor, np.ndarray] = {}
        for (size, color) in group:
            shape = (len(idx), size[1], size[0], 1 if color == "gray" else 3)
            arr = load_array(paths[(size, color)], shape=shape, dtype=np.uint8)
            if arr is not None:
                found[(size, color)] = arr
        missing = [sc for sc in group if sc not in found]
        if missing:
            sizes = list(dict.fromkeys(size for size, _ in missing))
            rgb = dict(zip(sizes, ds._load_split_frames_sizes(condition, split, idx, sizes)))
            for size, color in missing:
                arr = ds._to_color(rgb[size], color)
                save_array(paths[(size, color)], arr)
                found[(size, color)] = arr
    return found[group[0]]


def cached_frames_at(ds: "Dataset", condition: str, split: str, local, size: tuple[int, int]) -> np.ndarray | None:
    """Frames ``local`` (indices within the split) of ``condition``'s ``split`` as ``(N, H, W, 3)``
    RGB uint8 at ``size = (W, H)``, resized from the largest RGB copy of the split in the frame cache
    that is at least ``size`` in both sides; ``None`` where there is none (or it does not read as
    one: wrong shape or type). For pictures only: a resized copy is not the one-size path's bytes.
    """
    from .image_files import resize_frame

    try:
        folder = ds._frame_path(condition, split, size, "rgb").parent
        names = [p.name for p in folder.iterdir()] if folder.is_dir() else []
    except OSError:
        return None
    prefix, best = f"{condition}-{split}-", None
    for name in names:
        if not (name.startswith(prefix) and name.endswith("-rgb.npy")):
            continue
        w, _, h = name[len(prefix):-len("-rgb.npy")].partition("x")
        if w.isdigit() and h.isdigit() and int(w) >= size[0] and int(h) >= size[1]:
            if best is None or int(w) * int(h) > best[0] * best[1]:
                best = (int(w), int(h), folder / name)
    if best is None:
        return None
    n = len(ds.indices(condition, split))
    try:
        arr = np.load(best[2], mmap_mode="r", allow_pickle=False)  # only the rows shown are read
        if arr.shape != (n, best[1], best[0], 3) or arr.dtype != np.uint8:
            return None
        return np.stack([resize_frame(np.asarray(arr[int(i)]), size) for i in local])
    except (OSError, ValueError, IndexError):
        return None
