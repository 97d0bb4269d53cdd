"""gmberton's VPR-datasets-downloader layout (Berton et al., CVPR 2022 benchmark).

On disk::

    <root>/images/test/database/@0543256.96@4178906.74@10@S@37.75@-122.51@…@.jpg
    <root>/images/test/queries/…            (SVOX, SF-XL: gallery/ or several queries_<x>/ folders)
    <root>/images/train/database|queries/   (optional: training frames for the learned methods)
    <root>/images/val/…                     (optional)

File names hold the labels, ``@``-separated: ``@ UTM_east @ UTM_north @ UTM_zone_number @
UTM_zone_letter @ latitude @ longitude @ pano_id @ tile_num @ heading @ pitch @ roll @ height @
timestamp @ note @ extension`` — only the two UTM fields are needed. Images may sit in sub-folders
(searched recursively). Ground truth as that community computes it: every database image within
``radius`` metres (UTM, default 25 m) of a query is a true match, found with scikit-learn's
``NearestNeighbors.radius_neighbors``. The database is the reference; each query folder is one
query condition. Frames are in no route order (retrieval), so SeqSLAM is reported n/a unless the
user declares ``ordered=true`` (then frames are in natural file-name order).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.errors import DatasetError
from vprbench.plugins.dataset_registry import register_layout
from vprbench.scoring.ground_truth import GroundTruth

from .base import ImageFileDataset, Split, SplitSpec, content_digests
from .image_files import load_image_files
from .configs import UtmLayoutConfig
from .folder import IMAGE_EXTENSIONS, natural_key, refuse_dangling

DATABASE_NAMES = ("database", "gallery")
QUERY_PREFIX = "queries"


def looks_like_utm_layout(root: Path) -> bool:
    """``root/images/<split>/`` holds a database (or gallery) folder, for some split."""
    images = Path(root) / "images"
    return images.is_dir() and any((images / s / d).is_dir() for s in ("test", "val", "train") for d in DATABASE_NAMES)


def list_images_recursive(folder: Path) -> list[Path]:
    """Image files under ``folder`` (sub-folders included, those that are symbolic links too; hidden
    files skipped), natural order, paths as reached from ``folder`` (a linked folder keeps its name).

    Raises:
        DatasetError: an entry is a symbolic link to nothing, or a linked folder leads to one already
            walked (a loop, or images that would count twice).
    """
    folder = Path(folder)
    found: list[Path] = []
    walked = {os.path.realpath(folder): folder}
    def unreadable(exc: OSError) -> None:
        raise DatasetError(f"cannot list {exc.filename}: {exc.strerror}; make it readable or move it out of {folder}")

    for top, dirs, files in os.walk(folder, followlinks=True, onerror=unreadable):
        for d in dirs:  # every folder walked is registered first, so two ways to one folder always meet here
            path = Path(top) / d
            real = os.path.realpath(path)
            if real in walked:
                raise DatasetError(f"{path} leads to {real}, which is already walked as {walked[real]}: its images "
                                   "would count twice (or a link loops back); remove the symbolic link")
            walked[real] = path
        for name in files:
            path = Path(top) / name
            if name.startswith("."):
                continue
            refuse_dangling(path, "its image" if path.suffix.lower() in IMAGE_EXTENSIONS else "what it held")
            if path.suffix.lower() in IMAGE_EXTENSIONS and path.is_file():
                found.append(path)
    found.sort(key=lambda p: natural_key(p.relative_to(folder)))
    return found


def utm_of(paths: list[Path]) -> np.ndarray:
    """``(N, 2)`` float64 UTM (east, north) metres from ``@east@north@…`` file names.

    Raises:
        DatasetError: a name lacks the two numeric fields (names the file and the format).
    """
    out = np.empty((len(paths), 2), np.float64)
    for i, p in enumerate(paths):
        fields = p.name.split("@")
        try:
            out[i] = float(fields[1]), float(fields[2])
        except (IndexError, ValueError):
            raise DatasetError(
                f"{p}: the file name does not start with @UTM_east@UTM_north@ (VPR-datasets-downloader format "
                "@ UTM_east @ UTM_north @ UTM_zone_number @ … @ extension); rename it or remove it") from None
    if not np.isfinite(out).all():
        bad = paths[int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])]
        raise DatasetError(f"{bad}: its UTM coordinates are not finite numbers; fix the file name")
    return out


class UtmLayoutDataset(ImageFileDataset):
    """A dataset in VPR-datasets-downloader layout; conditions: the database, then each query folder.

    recall@N divides by every query (:attr:`recall_over` ``all``), as that community's evaluation
    code does (gmberton/VPR-methods-evaluation ``main.py``: ``recalls / test_ds.num_queries``).

    Args:
        root: the dataset folder (holding ``images/``).
        radius: metres within which a database image is a true match of a query (> 0).
        split: ``test`` or ``val``, the ``images/`` sub-folder scored.
        reference: the database folder name (default ``database``, else ``gallery``).
        conditions: query folders to score, in order (default every ``queries*`` folder).
        ordered: the frames are in route order (natural file-name order): SeqSLAM is scored too.
        name: name in results (default: the root folder's name).
    """

    recall_over = "all"

    def __init__(self, root: str | Path, *, radius: float = 25.0, split: str = "test", reference: str | None = None,
                 conditions: list[str] | None = None, ordered: bool = False, name: str | None = None) -> None:
        super().__init__()
        self.root = Path(root).expanduser()
        self.name = name or self.root.name
        self.radius = float(radius)
        self.ordered = bool(ordered)
        self.eval_split = split
        base = self.root / "images" / split
        if not base.is_dir():
            raise DatasetError(f"{self.root}: no images/{split}/ folder (VPR-datasets-downloader layout); "
                               f"choose another split with --set dataset.split=… (test or val)")
        for p in base.iterdir():
            if p.name.lower().startswith(QUERY_PREFIX) or p.name in DATABASE_NAMES:
                refuse_dangling(p, "a query or database folder")
        database = reference or next((d for d in DATABASE_NAMES if (base / d).is_dir()), None)
        if database is None or not (base / database).is_dir():
            raise DatasetError(f"{base}: no database folder {database or 'database/ or gallery/'}; the reference "
                               "images go in images/<split>/database/ (or pass --set dataset.reference=FOLDER)")
        queries = list(conditions) if conditions else sorted(
            (p.name for p in base.iterdir() if p.is_dir() and p.name.lower().startswith(QUERY_PREFIX)), key=natural_key)
        missing = [q for q in queries if not (base / q).is_dir()]
        if missing or not queries:
            raise DatasetError(f"{base}: no query folder {', '.join(missing) or 'queries*/'}; put the query images "
                               "in images/<split>/queries/ (or name the folders with --set dataset.conditions=…)")
        self.conditions = [database, *queries]
        self.files = {c: list_images_recursive(base / c) for c in self.conditions}
        train = self.root / "images" / "train"
        self.train_files = {c: list_images_recursive(train / c) for c in ("database", "queries") if (train / c).is_dir()}
        for c, f in self.files.items():
            if not f:
                raise DatasetError(f"{base / c} holds no images")
        self._utm = {c: utm_of(f) for c, f in self.files.items()}
        self.split = SplitSpec()
        self.description = f"VPR-datasets-downloader layout at {self.root} ({split} split, {self.radius:g} m)"
        if not self.train_files:
            self.order_notes.append(f"no images/train/ folder under {self.root}: learned methods have no training frames")

    # ------------------------------------------------------------------------ Dataset contract
    def indices(self, condition: str, split: Split) -> np.ndarray:
        if split == "train":
            return np.arange(len(self.train_files.get(condition, [])))
        self._check_condition(condition)
        return np.arange(len(self.files[condition]))

    def condition_folder(self, condition: str) -> Path | None:
        """``images/<split>/<condition>``: images may sit in its sub-folders, and their names keep them."""
        return self.root / "images" / self.eval_split / condition

    def train_conditions(self) -> list[str]:
        return list(self.train_files) if len(self.train_files) == 2 else []

    def _load_split_frames(self, condition: str, split: Split, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        files = self.train_files[condition] if split == "train" else self.files[condition]
        return load_image_files([files[i] for i in indices], size, desc=f"load {self.name}/{split}/{condition}",
                                notes=self.order_notes)

    def _load_frames(self, condition: str, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        return self._load_split_frames(condition, "test", indices, size)

    def positions(self, condition: str) -> np.ndarray | None:
        return self._utm.get(condition)  # test conditions only (train/queries may have no test twin)

    def train_set(self, size: tuple[int, int], color: str = "rgb"):
        train = super().train_set(size, color)
        train.places = None  # database and query images of one place share no index
        return train

    def source_fingerprint(self) -> dict[str, Any]:
        def listing(files: dict[str, list[Path]], base: Path) -> dict[str, list]:
            return {c: list(zip((str(p.relative_to(base / c)) for p in f), content_digests(f))) for c, f in files.items()}
        return {"root": str(self.root.resolve()), "split": self.eval_split, "radius_m": self.radius,
                "ordered": self.ordered, "files": listing(self.files, self.root / "images" / self.eval_split),
                "train": listing(self.train_files, self.root / "images" / "train")}

    def condition_pairs(self, ordered: bool = False) -> list[tuple[str, str]]:
        """The database against each query folder (ground truth exists for these pairs only)."""
        return [(self.conditions[0], q) for q in self.conditions[1:]]

    def ground_truth(self, ref: str, query: str) -> GroundTruth:
        """Database images within ``radius`` metres of each query (scikit-learn radius search)."""
        from sklearn.neighbors import NearestNeighbors

        if ref != self.conditions[0] or query not in self.conditions[1:]:
            raise DatasetError(f"dataset {self.name!r}: ground truth exists only from {self.conditions[0]!r} to a "
                               f"query folder ({', '.join(self.conditions[1:])})")
        knn = NearestNeighbors().fit(self._utm[ref])
        lists = knn.radius_neighbors(self._utm[query], radius=self.radius, return_distance=False)
        return GroundTruth([np.sort(np.asarray(m, dtype=np.int64)) for m in lists], len(self._utm[ref]), "positions")

    def info(self) -> dict[str, Any]:
        out = super().info()
        out["ground_truth"] = {"kind": "utm", "radius_m": self.radius}
        out["train_frames"] = {c: len(f) for c, f in self.train_files.items()}
        return out


@register_layout("vpr-datasets-downloader", recognise=looks_like_utm_layout, config=UtmLayoutConfig,
                 doc="VPR-datasets-downloader (Pitts30k, MSLS, Tokyo 24/7, SF-XL, SVOX…): UTM within 25 m; SeqSLAM only "
                     "if ordered", layout="images/test/database/ images/test/queries*/ @east@north@…@.jpg [images/train/]",
                 priority=200)
def open_utm_layout(spec: str, config: UtmLayoutConfig) -> UtmLayoutDataset:
    """The :class:`UtmLayoutDataset` at ``spec`` with a :class:`~vprbench.datasets.configs.UtmLayoutConfig`."""
    return UtmLayoutDataset(spec, **vars(config))
