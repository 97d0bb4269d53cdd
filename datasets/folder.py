"""Folder traversals: ``root/<condition>/`` image folders of the same route.

Frames are taken in natural numeric order (``img2.png`` before ``img10.png``). Ground truth is
index-aligned with a tolerance in frames, or — where every condition folder holds a
``positions.csv`` (columns ``x,y`` in metres, optionally ``filename``; one row per image) —
by distance with a radius in metres.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from vprbench.errors import DatasetError

from .base import Dataset, SplitSpec, load_image_files

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


def natural_key(path: Path) -> list:
    """Sort key that orders embedded numbers numerically: ``a2`` < ``a10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()), key=natural_key)


def as_int(value: Any, name: str) -> int | None:
    if value is None or value == "" or (isinstance(value, str) and value.lower() == "none"):
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        raise DatasetError(f"dataset parameter {name}={value!r} must be an integer") from None


def as_float(value: Any, name: str) -> float | None:
    if value is None or (isinstance(value, str) and value.lower() == "none"):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise DatasetError(f"dataset parameter {name}={value!r} must be a number") from None


def as_list(value: Any) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return [str(v) for v in value]


class FolderDataset(Dataset):
    """One sub-folder of images per condition under ``root``.

    Args:
        root: the dataset folder.
        conditions: condition folders to use, in order (the first is the reference); default
            every sub-folder with images, sorted by name.
        tolerance: frames either side that count as the same place (index-aligned ground truth).
        radius: metres, for ``positions.csv`` ground truth.
        train_frames, test_frames: split sizes (see :class:`~vprbench.datasets.base.SplitSpec`).
        name: dataset name in results (default: the folder name).
    """

    def __init__(self, root: str | Path, *, conditions: Sequence[str] | str | None = None, tolerance: Any = 1,
                 radius: Any = 10.0, train_frames: Any = None, test_frames: Any = None, name: str | None = None,
                 **unknown: Any) -> None:
        super().__init__()
        if unknown:
            raise DatasetError(
                f"folder dataset {root}: unknown parameter(s) {', '.join(sorted(unknown))}; known: conditions, "
                "tolerance, radius, train_frames, test_frames, name"
            )
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise DatasetError(f"dataset folder {self.root} does not exist; check the path (one sub-folder of images per condition)")
        self.name = name or self.root.name
        available = sorted(p.name for p in self.root.iterdir() if p.is_dir() and list_images(p))
        wanted = as_list(conditions) or available
        missing = [c for c in wanted if c not in available]
        if missing:
            raise DatasetError(
                f"dataset {self.name!r}: no image folder {', '.join(str(self.root / c) for c in missing)}; "
                f"folders with images: {', '.join(available) or '(none)'}"
            )
        if len(wanted) < 2:
            raise DatasetError(
                f"dataset {self.name!r} at {self.root} needs at least two condition folders of images, found "
                f"{', '.join(wanted) or 'none'}; put each traversal in its own sub-folder (e.g. summer/, winter/)"
            )
        self.conditions = list(wanted)
        self.files = {c: list_images(self.root / c) for c in self.conditions}
        self.tolerance = as_int(tolerance, "tolerance") or 0
        self.radius = as_float(radius, "radius")
        self.split = SplitSpec(as_int(train_frames, "train_frames"), as_int(test_frames, "test_frames"))
        self._positions = self._read_positions()
        self.description = f"folder traversals at {self.root}"
        if self._positions is None:
            lengths = {c: len(f) for c, f in self.files.items()}
            if len(set(lengths.values())) > 1:
                detail = ", ".join(f"{c}: {n}" for c, n in lengths.items())
                raise DatasetError(
                    f"dataset {self.name!r}: traversals have unequal lengths ({detail}) but ground truth is "
                    "index-aligned; give every condition folder the same frames, or add positions.csv (x,y in "
                    "metres) to every condition folder"
                )
        for c in self.conditions:  # validate the split early, with the condition in the message
            self.indices(c, "test")
            if self.split.train_frames is not None:
                self.indices(c, "train")

    def n_frames(self, condition: str) -> int:
        self._check_condition(condition)
        return len(self.files[condition])

    def _load_frames(self, condition: str, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        paths = [self.files[condition][i] for i in indices]
        return load_image_files(paths, size, desc=f"load {self.name}/{condition}")

    def source_fingerprint(self) -> dict[str, Any]:
        return {
            "root": str(self.root.resolve()),
            "files": {c: [(p.name, p.stat().st_size) for p in f] for c, f in self.files.items()},
            "tolerance": self.tolerance,
            "radius": self.radius if self._positions is not None else None,
        }

    def positions(self, condition: str) -> np.ndarray | None:
        return None if self._positions is None else self._positions[condition]

    def _read_positions(self) -> dict[str, np.ndarray] | None:
        csvs = {c: self.root / c / "positions.csv" for c in self.conditions}
        present = [c for c, p in csvs.items() if p.is_file()]
        if not present:
            return None
        if len(present) != len(self.conditions):
            absent = [str(csvs[c]) for c in self.conditions if c not in present]
            raise DatasetError(f"dataset {self.name!r}: positions.csv missing in {', '.join(absent)}; add it everywhere or nowhere")
        if self.radius is None:
            raise DatasetError(f"dataset {self.name!r} has positions.csv files; set radius (metres), e.g. --set dataset.radius=10")
        out = {}
        for c, path in csvs.items():
            try:
                table = pd.read_csv(path)
            except Exception as exc:  # noqa: BLE001
                raise DatasetError(f"cannot read {path}: {exc}; expected a CSV with columns x,y (metres)") from None
            if not {"x", "y"} <= set(table.columns):
                raise DatasetError(f"{path} needs columns x and y (metres), has {', '.join(table.columns)}")
            if "filename" in table.columns:
                by_name = table.set_index("filename")
                names = [p.name for p in self.files[c]]
                missing = [n for n in names if n not in by_name.index]
                if missing:
                    raise DatasetError(f"{path} has no row for {missing[0]} (and {len(missing) - 1} more images)")
                table = by_name.loc[names]
            elif len(table) != len(self.files[c]):
                raise DatasetError(f"{path} has {len(table)} rows for {len(self.files[c])} images; one row per image in file order")
            out[c] = table[["x", "y"]].to_numpy(np.float64)
        return out
