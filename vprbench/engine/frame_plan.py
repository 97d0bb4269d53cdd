"""Which frames a run will ask each dataset for, said before the first one is loaded.

The methods of a run want a dataset's frames at their own sizes and colour modes; told all of them
up front (the frames stage, :meth:`~vprbench.datasets.base.Dataset.cache_frames`), a dataset decodes each image (or
renders each synthetic frame) once per traversal split for every size, instead of once per size.
Methods that cannot run here (missing weights: :meth:`~vprbench.plugins.method.Method.availability`)
and methods that read no frames are left out, so no frame is made for nothing.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from vprbench.plugins.method import Method

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset


def frame_needs(method: Method, dataset: "Dataset") -> list[tuple[str, tuple[int, int], str]]:
    """``(split, (W, H), color)`` of the frames ``method`` will read from ``dataset``: the test
    split, and the training split where it fits on frames (learned, or a ``fit`` of its own)."""
    if not method.reads_frames or type(method).availability():
        return []
    size, color = tuple(method.input_size), method.color
    needs = [("test", size, color)]
    fits = method.learned or type(method).fit is not Method.fit
    if fits and dataset.has_train():
        needs.insert(0, ("train", size, color))
    return needs
