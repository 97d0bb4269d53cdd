"""Folder traversals: ``root/<condition>/`` image folders of the same route.

Frames are taken in natural numeric order (``img2.png`` before ``img10.png``, decimals as numbers:
``1700000000.25.png`` before ``1700000000.5.png``); files whose name starts with ``.`` are skipped.
The first condition is the reference (see :class:`FolderDataset` for how it is chosen). Ground truth
is index-aligned with a tolerance in frames, or — where every condition folder holds a
``positions.csv`` (columns ``x,y`` in metres, optionally ``filename``; one row per image) —
by distance with a radius in metres. Notes on the choices made (reference, order, skipped files,
mixed image sizes) are collected in ``order_notes``.
"""
from __future__ import annotations

import mimetypes
import os
import re
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd
from natsort import natsort_keygen, ns

from vprbench.errors import ConfigError, DatasetError
from vprbench.params import build
from vprbench.plugins.dataset_registry import register_layout
from vprbench.store.atomic import sha256_bytes

from .base import ImageFileDataset, SplitSpec, content_digests
from .configs import FolderConfig
from .name_alignment import check_aligned_names, name_differences

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


_NATSORT_KEY = natsort_keygen(alg=ns.FLOAT | ns.NOEXP | ns.IGNORECASE)  # unsigned decimals, no exponent
_DOTTED_NUMBERS = re.compile(r"\.?\d+(?:\.\d+)*")
_NOT_A_DECIMAL_POINT = "\u2024"  # stands in for a dot that separates numbers (never a digit, never ".")


def _protect_dots(stem: str) -> str:
    """Keep only dots that are decimal points: ``1700000000.25`` stays a decimal, while the dot of
    ``image.10`` (no digit before it) and those of ``2023.01.15`` / ``v1.10.2`` (dotted chains) separate
    whole numbers."""
    def fix(m: re.Match) -> str:
        text = m.group(0)
        lead = ""
        if text.startswith("."):
            lead, text = _NOT_A_DECIMAL_POINT, text[1:]
        if text.count(".") > 1:
            text = text.replace(".", _NOT_A_DECIMAL_POINT)
        return lead + text
    return _DOTTED_NUMBERS.sub(fix, stem)


def _integer_key(name: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def natural_key(path: Path) -> tuple:
    """Sort key that orders embedded numbers as numbers, case ignored.

    ``img2`` < ``img10``; decimals count (``1700000000.25`` < ``1700000000.5``, ``frame_1`` <
    ``frame_1.2`` < ``frame_2``); no sign or exponent is read (``images-00010`` is 10, ``1e5`` is 1, e, 5).
    Ties (numbers beyond float precision, such as nanosecond stamps) fall back to exact integers, then the name.
    """
    path = Path(path)
    return (_NATSORT_KEY(_protect_dots(path.stem)), _integer_key(path.name), path.name)


def _unread_images(paths: list[Path]) -> Counter:
    """Suffix → count of the files in ``paths`` that are images of a type vprbench does not read
    (``.gif``, ``.heic``, …: an ``image/*`` type by file name)."""
    return Counter(p.suffix.lower() for p in paths if p.suffix.lower() not in IMAGE_EXTENSIONS
                   and (mimetypes.guess_type(p.name)[0] or "").startswith("image/"))


def list_images(folder: Path, notes: list[str] | None = None) -> list[Path]:
    """Image files of ``folder`` in :func:`natural_key` order.

    Files whose name starts with ``.`` (hidden files, macOS ``._*`` AppleDouble files) are skipped.
    Where ``notes`` is a list, notes on skipped files (hidden ones, images of a type vprbench does
    not read, e.g. ``.gif``) and on names without numbers are appended.

    Raises:
        DatasetError: an image name is a symbolic link to nothing (:func:`refuse_dangling`).
    """
    folder = Path(folder)
    images, hidden, others = [], 0, []
    for p in folder.iterdir():
        if p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith("."):
            refuse_dangling(p)
        if p.suffix.lower() not in IMAGE_EXTENSIONS or not p.is_file():
            if not p.name.startswith(".") and p.is_file():
                others.append(p)
            continue
        if p.name.startswith("."):
            hidden += 1
        else:
            images.append(p)
    images.sort(key=natural_key)
    if notes is not None:
        if hidden:
            notes.append(f"ignored {hidden} hidden image file{'s' if hidden != 1 else ''} (names starting with '.', "
                         f"e.g. macOS ._* files) in {folder}")
        unread = _unread_images(others)
        if unread and images:
            notes.append(f"ignored {sum(unread.values())} image file(s) of a type vprbench does not read "
                         f"({', '.join(f'{n} {s}' for s, n in unread.most_common())}) in {folder}; it reads "
                         f"{', '.join(IMAGE_EXTENSIONS)} — convert them if they are frames of the traversal")
        if images and not any(ch.isdigit() for p in images for ch in p.stem):
            notes.append(f"frame order of condition {folder.name!r}: its file names carry no numbers, so frames are in "
                         f"alphabetical order (case ignored) — check that this is the route order ({folder})")
    return images


def refuse_dangling(path: Path, what: str = "its frame") -> None:
    """Raise :class:`DatasetError` where ``path`` is a symbolic link whose target does not exist: left
    out, ``what`` would vanish without a word (a frame would also shift index-aligned ground truth)."""
    if path.is_symlink() and not path.exists():
        raise DatasetError(f"{path} is a symbolic link to {os.readlink(path)}, which does not exist; restore what "
                           f"it points to or remove the link (left out, {what} would be lost without a word)")


def condition_folders(root: Path, notes: list[str]) -> list[str]:
    """The sub-folders of ``root`` that hold images (names starting with ``.`` skipped), in
    natural order; a sub-folder that holds none is never dropped without a word.

    Raises:
        DatasetError: a sub-folder holds only images of a type vprbench does not read (``.gif``,
            ``.heic``, …): it is meant as a condition, and leaving it out would average Table 1
            over fewer pairs; an entry of ``root`` is a symbolic link to nothing.

    An empty sub-folder, or one with other files only, is left out with a note in ``notes``.
    """
    found = []
    for p in Path(root).iterdir():
        if not p.name.startswith("."):
            refuse_dangling(p, "a condition folder")
    for p in sorted((p for p in Path(root).iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: natural_key(Path(p.name))):
        if list_images(p):
            found.append(p.name)
            continue
        files = [f for f in p.iterdir() if f.is_file() and not f.name.startswith(".")]
        unread = _unread_images(files)
        if unread:
            kinds = ", ".join(f"{n} {s}" for s, n in unread.most_common())
            raise DatasetError(f"{p} holds only images of a type vprbench does not read ({kinds}); convert them to "
                               f"one of {', '.join(IMAGE_EXTENSIONS)}, move the folder out of {root}, or choose the "
                               "conditions with --set dataset.conditions=A,B")
        what = "is empty" if not any(p.iterdir()) else f"holds no images ({len(files)} other file(s))"
        notes.append(f"left out the sub-folder {p.name!r} of {root}: it {what}, so it is no condition")
    return found


REFERENCE_PREFIXES = ("ref", "reference", "database", "db")
QUERY_PREFIXES = ("query", "queries")


def _folder_rank(name: str) -> int:
    """0: looks like a reference/database folder, 2: looks like a query folder, 1: anything else."""
    low = name.lower()
    if low.startswith(REFERENCE_PREFIXES):
        return 0
    if low.startswith(QUERY_PREFIXES):
        return 2
    return 1


class FolderDataset(ImageFileDataset):
    """One sub-folder of images per condition under ``root``.

    Of two conditions, the earlier is the pair's reference (the paper's protocol), so the first
    condition is the reference of every pair it is in. Order: ``reference``
    first when given, then ``conditions`` in the given order; with neither, folders whose names start
    with ``ref``/``reference``/``database``/``db`` come first, ``query``/``queries`` folders last, and
    the others in between in natural order. ``order_notes`` says which rule chose the reference.

    Args:
        root: the dataset folder.
        conditions: condition folders to use, in order (the first is the reference); default
            every sub-folder with images (names starting with ``.`` are skipped), ordered as above.
        reference: the condition to use as reference (put first); must be one of ``conditions``.
        tolerance: frames either side that count as the same place (index-aligned ground truth); >= 0.
        radius: metres, > 0, for ``positions.csv`` ground truth.
        train_frames, test_frames: split sizes (see :class:`~vprbench.datasets.base.SplitSpec`).
        name: dataset name in results (default: the folder name).
        ordered: the frames are in route order (default): SeqSLAM is scored; false: single-image
            matching only (SeqSLAM's rows are n/a, with the reason).
        check_names: index-aligned ground truth is refused where the frame numbers in the file names
            disagree at a position (:mod:`~vprbench.datasets.name_alignment`); false: positions alone pair frames.
    """

    def __init__(self, root: str | Path, *, conditions: Sequence[str] | None = None, reference: str | None = None,
                 tolerance: int = 1, radius: float | None = 10.0, train_frames: int | None = None,
                 test_frames: int | None = None, name: str | None = None, ordered: bool = True,
                 check_names: bool = True) -> None:
        super().__init__()
        if isinstance(conditions, str):  # Python callers may pass "a,b,c" like --set does
            conditions = [c.strip() for c in conditions.split(",") if c.strip()]
        checked = typed_folder_config(root, conditions=conditions, reference=reference, tolerance=tolerance,
                                      radius=radius, train_frames=train_frames, test_frames=test_frames, name=name,
                                      ordered=ordered, check_names=check_names)
        self.ordered = checked.ordered
        conditions, reference, tolerance, radius = checked.conditions, checked.reference, checked.tolerance, checked.radius
        train_frames, test_frames, name = checked.train_frames, checked.test_frames, checked.name
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise DatasetError(f"dataset folder {self.root} does not exist; check the path (one sub-folder of images per condition)")
        self.name = name or self.root.name
        if conditions:  # chosen by name: other sub-folders are not looked at
            available = sorted((p.name for p in self.root.iterdir()
                                if p.is_dir() and not p.name.startswith(".") and list_images(p)),
                               key=lambda n: natural_key(Path(n)))
        else:
            available = condition_folders(self.root, self.order_notes)
        self.conditions = self._order_conditions(available, list(conditions) if conditions else None, reference)
        self.files = {c: list_images(self.root / c, self.order_notes) for c in self.conditions}
        self.tolerance = int(tolerance)
        if self.tolerance < 0:
            raise DatasetError(
                f"dataset {self.name!r}: tolerance={self.tolerance} is negative; use 0 (only the same frame) or more "
                "frames either side, e.g. --set dataset.tolerance=1"
            )
        self.radius = None if radius is None else float(radius)
        if self.radius is not None and not self.radius > 0:
            raise DatasetError(
                f"dataset {self.name!r}: radius={self.radius} must be a positive distance in metres, e.g. --set dataset.radius=10"
            )
        self.split = SplitSpec(train_frames, test_frames)
        self._positions = self._read_positions()
        self.description = f"folder traversals at {self.root}"
        if self._positions is None:
            lengths = {c: len(f) for c, f in self.files.items()}
            if len(set(lengths.values())) > 1:
                detail = ", ".join(f"{c}: {n}" for c, n in lengths.items())
                raise DatasetError(
                    f"dataset {self.name!r}: traversals have unequal lengths ({detail}) but ground truth is "
                    f"index-aligned; {name_differences(self.files)}; give every condition folder the same frames, or add "
                    "positions.csv (x,y in metres) to every condition folder"
                )
            if checked.check_names:
                check_aligned_names(self.name, self.files, self.order_notes)
            else:
                self.order_notes.append("index-aligned ground truth is not checked against the file names "
                                        "(check_names=false): frame i of every condition is taken as the same place")
        for c in self.conditions:  # validate the split early, with the condition in the message
            self.indices(c, "test")
            if self.split.train_frames is not None:
                self.indices(c, "train")

    def _order_conditions(self, available: list[str], wanted: list[str] | None, reference: Any) -> list[str]:
        """The conditions in order, reference first; notes which rule chose the reference."""
        hint = "pass --set dataset.reference=NAME to choose"
        if wanted:
            repeated = sorted({c for c in wanted if wanted.count(c) > 1})
            if repeated:
                raise DatasetError(
                    f"dataset {self.name!r}: conditions name {', '.join(repeated)} more than once; list each condition "
                    "folder once"
                )
            missing = [c for c in wanted if c not in available]
            if missing:
                raise DatasetError(
                    f"dataset {self.name!r}: no image folder {', '.join(str(self.root / c) for c in missing)}; "
                    f"folders with images: {', '.join(available) or '(none)'}"
                )
            order = list(wanted)
        else:
            order = sorted(available, key=_folder_rank)  # stable: natural order within each group
        if len(order) < 2:
            raise DatasetError(
                f"dataset {self.name!r} at {self.root} needs at least two condition folders of images, found "
                f"{', '.join(order) or 'none'}; put each traversal in its own sub-folder (e.g. summer/, winter/)"
            )
        if reference is not None and str(reference).strip():
            reference = str(reference).strip()
            if reference not in order:
                raise DatasetError(
                    f"dataset {self.name!r}: reference={reference!r} is not one of its conditions "
                    f"({', '.join(order)}); pass one of those"
                )
            order.remove(reference)
            order.insert(0, reference)
            self.order_notes.append(f"reference condition: {reference} (from reference=)")
        elif wanted:
            self.order_notes.append(f"reference condition: {order[0]} (first of the given conditions; {hint})")
        elif any(_folder_rank(c) != 1 for c in order):
            self.order_notes.append(f"reference condition: {order[0]} (recognised from the folder name; {hint})")
        else:
            self.order_notes.append(f"reference condition: {order[0]} (first folder in natural name order; {hint})")
        return order

    def source_fingerprint(self) -> dict[str, Any]:
        """File names in frame order with their content hashes, positions and ground-truth settings."""
        return {
            "root": str(self.root.resolve()),
            "files": {c: list(zip((p.name for p in f), content_digests(f))) for c, f in self.files.items()},
            "tolerance": self.tolerance,
            "radius": self.radius if self._positions is not None else None,
            "positions": None if self._positions is None else {
                c: sha256_bytes(np.ascontiguousarray(pos).tobytes()) for c, pos in self._positions.items()},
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
                table = pd.read_csv(path, dtype={"filename": str})
            except Exception as exc:  # noqa: BLE001
                raise DatasetError(f"cannot read {path}: {exc}; expected a CSV with columns x,y (metres)") from None
            if not {"x", "y"} <= set(table.columns):
                raise DatasetError(f"{path} needs columns x and y (metres), has {', '.join(map(str, table.columns))}")
            coords = np.empty((len(table), 2), np.float64)
            for k, col in enumerate(("x", "y")):
                values = pd.to_numeric(table[col], errors="coerce").to_numpy(np.float64)
                bad = np.flatnonzero(~np.isfinite(values))
                if bad.size:
                    i = int(bad[0])
                    which = f" ({table['filename'].iloc[i]})" if "filename" in table.columns else ""
                    raise DatasetError(
                        f"{path}: row {i + 1}{which} has {col}={table[col].iloc[i]!r}, not a finite number "
                        f"({bad.size} such row{'s' if bad.size != 1 else ''}); give every row numeric x,y in metres"
                    )
                coords[:, k] = values
            if "filename" in table.columns:
                listed = table["filename"].astype(str).str.strip().tolist()
                repeated = pd.Series(listed)[pd.Series(listed).duplicated()].unique().tolist()
                if repeated:
                    raise DatasetError(
                        f"{path}: filename {repeated[0]} appears more than once ({len(repeated)} repeated "
                        "name(s)); keep one row per image"
                    )
                row_of = {n: i for i, n in enumerate(listed)}
                names = [p.name for p in self.files[c]]
                missing = [n for n in names if n not in row_of]
                if missing:
                    raise DatasetError(
                        f"{path} has no row for {missing[0]} (and {len(missing) - 1} more images); add one row per "
                        "image of the folder"
                    )
                coords = coords[[row_of[n] for n in names]]
                unused = [n for n in listed if n not in set(names)]
                if unused:
                    self.order_notes.append(
                        f"{path} has rows for {len(unused)} file(s) that {c}/ does not hold (first: {unused[0]}); "
                        "those rows are unused — restore the files if a copy lost them")
            elif len(table) != len(self.files[c]):
                raise DatasetError(f"{path} has {len(table)} rows for {len(self.files[c])} images; one row per image in file order")
            out[c] = coords
        return out


def typed_folder_config(root: Any, **values: Any) -> FolderConfig:
    """The values as a checked :class:`FolderConfig` (types and ranges, as ``--set`` gets them)."""
    try:
        return build(FolderConfig, values, "dataset", label=f"dataset {Path(str(root)).name}")
    except ConfigError as exc:
        raise DatasetError(str(exc)) from None


def looks_like_folder(path: Path) -> bool:
    """Any folder can be read as one sub-folder of images per condition (the fallback layout)."""
    return Path(path).is_dir()


@register_layout("folder", recognise=looks_like_folder, config=FolderConfig,  # the fallback: tried last
                 doc="one sub-folder of images per condition, frames in natural name order", layout="<condition>/<images>",
                 priority=1000)
def open_folder(spec: str, config: FolderConfig) -> FolderDataset:
    """The :class:`FolderDataset` at ``spec`` with a :class:`~vprbench.datasets.configs.FolderConfig`."""
    return FolderDataset(spec, **vars(config))
