"""VPR_Tutorial layout (Schubert et al. 2023, github stschubert/VPR_Tutorial): two image folders and
boolean ground-truth matrices.

On disk::

    <root>/<database folder>/*.jpg     e.g. StLucia_small/100909_0845/, GardensPoint/day_right/
    <root>/<query folder>/*.jpg        e.g. StLucia_small/180809_1545/, GardensPoint/night_right/
    <root>/GT.npz                      arrays GThard and (optional) GTsoft, shape (n_database, n_query)
      or <root>/GThard.npy [+ GTsoft.npy]

``GThard[r, q]``: database image ``r`` is a true match of query ``q``. ``GTsoft`` marks the places
that are close enough not to be wrong; entries in ``GTsoft`` but not in ``GThard`` are "don't
care": a best match there counts neither as a true nor as a false positive (as the tutorial's
``createPR(S, GThard, GTsoft)`` makes sure by giving them the lowest similarity). Images are in
natural file-name order (the tutorial sorts them by name), which for its datasets is route order;
pass ``ordered=false`` for a set of unordered images (SeqSLAM is then reported n/a).
"""
from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.errors import DatasetError
from vprbench.plugins.dataset_registry import register_layout
from vprbench.scoring.ground_truth import GroundTruth

from .base import ImageFileDataset, SplitSpec, content_digests
from .configs import GtMatrixConfig
from .name_alignment import note_text_order
from .folder import _folder_rank, condition_folders, list_images, natural_key

NPZ_FILE = "GT.npz"
NPY_FILES = ("GThard.npy", "GTsoft.npy")


def looks_like_gt_matrix(root: Path) -> bool:
    root = Path(root)
    return (root / NPZ_FILE).is_file() or (root / NPY_FILES[0]).is_file()


class GtMatrixDataset(ImageFileDataset):
    """Two image folders (database first) with ``GThard``/``GTsoft`` matrices; test only.

    Args:
        root: the dataset folder.
        reference: the database folder (default: a ``ref*``/``database*``/``db*`` folder, else the
            first in natural order, as the tutorial's datasets name them).
        conditions: the two folders, database first.
        ordered: the frames are in route order (SeqSLAM is scored); false: single-image only.
        name: name in results (default: the folder name).
    """

    def __init__(self, root: str | Path, *, reference: str | None = None, conditions: list[str] | None = None,
                 ordered: bool = True, name: str | None = None) -> None:
        super().__init__()
        self.root = Path(root).expanduser()
        self.name = name or self.root.name
        self.ordered = bool(ordered)
        available = sorted(condition_folders(self.root, self.order_notes) if not conditions else
                           (p.name for p in self.root.iterdir()
                            if p.is_dir() and not p.name.startswith(".") and list_images(p)),
                           key=lambda n: (_folder_rank(n), natural_key(Path(n))))
        chosen = list(conditions) if conditions else list(available)
        if reference is not None:
            chosen = [reference, *[c for c in chosen if c != reference]]
        unknown = [c for c in chosen if c not in available]
        if unknown:
            raise DatasetError(f"{self.root}: no image folder {', '.join(unknown)}; it has {', '.join(available) or 'none'}")
        if len(chosen) != 2:
            raise DatasetError(f"{self.root}: GT matrices relate two image folders, found {len(chosen)} "
                               f"({', '.join(chosen)}); pass --set dataset.conditions=DATABASE,QUERY")
        self.conditions = chosen
        self.order_notes.append(f"reference (database) {chosen[0]!r}, query {chosen[1]!r} "
                                "(--set dataset.reference=NAME to choose)")
        self.files = {c: list_images(self.root / c, self.order_notes) for c in self.conditions}
        self.split = SplitSpec()
        self.description = f"VPR_Tutorial layout at {self.root}"
        self._gt = self._read_ground_truth()
        note_text_order(self.files, NPZ_FILE if (self.root / NPZ_FILE).is_file() else NPY_FILES[0], self.order_notes)

    def source_fingerprint(self) -> dict[str, Any]:
        return {"root": str(self.root.resolve()), "ordered": self.ordered, "gt_sha256": self._gt_sha256,
                "files": {c: list(zip((p.name for p in f), content_digests(f))) for c, f in self.files.items()}}

    def condition_pairs(self, ordered: bool = False) -> list[tuple[str, str]]:
        return [(self.conditions[0], self.conditions[1])]

    def ground_truth(self, ref: str, query: str) -> GroundTruth:
        if (ref, query) != tuple(self.conditions):
            raise DatasetError(f"dataset {self.name!r} has ground truth only for {self.conditions[0]} → {self.conditions[1]}")
        return self._gt

    def info(self) -> dict[str, Any]:
        out = super().info()
        out["ground_truth"] = {"kind": "matrix", "soft": self._gt.soft is not None}
        return out

    def _read_ground_truth(self) -> GroundTruth:
        """``GThard`` (and ``GTsoft``) as boolean ``(n_database, n_query)`` matrices.

        Only those two arrays are read, and each one's header (shape, dtype) is checked against the
        image counts before its data is decompressed: a small file cannot make the run allocate
        more than the matrices the folders call for (an unused or oversized array is never expanded).
        """
        n_r, n_q = len(self.files[self.conditions[0]]), len(self.files[self.conditions[1]])
        digest = hashlib.sha256()
        matrices: dict[str, np.ndarray] = {}
        where: dict[str, Path] = {}
        if (self.root / NPZ_FILE).is_file():
            path = self.root / NPZ_FILE
            data = path.read_bytes()
            digest.update(data)
            try:
                archive = zipfile.ZipFile(io.BytesIO(data))
                members = {info.filename.removesuffix(".npy"): info for info in archive.infolist()}
            except Exception as exc:  # noqa: BLE001
                raise DatasetError(f"cannot read {path}: {exc}") from None
            if "GThard" not in members:
                raise DatasetError(f"{path} has no array GThard (it has {', '.join(members) or 'none'}); "
                                   "save it with np.savez(path, GThard=…, GTsoft=…)")
            for label in ("GThard", "GTsoft"):
                if label in members:
                    matrices[label] = _read_member(archive, members[label], label, path, n_r, n_q, self.conditions)
                    where[label] = path
        else:
            for fname in NPY_FILES:
                path = self.root / fname
                if not path.is_file():
                    continue
                data = path.read_bytes()
                digest.update(data)
                matrices[fname[:-4]] = _read_checked(io.BytesIO(data), fname[:-4], path, n_r, n_q, self.conditions)
                where[fname[:-4]] = path
        self._gt_sha256 = digest.hexdigest()
        checked = [_as_bool_matrix(m, label, where[label], n_r, n_q, self.conditions) for label, m in matrices.items()]
        if len(checked) > 1:
            _check_soft_holds_hard(checked[0], checked[1], where["GTsoft"], self.conditions)
        return GroundTruth.from_matrices(checked[0], checked[1] if len(checked) > 1 else None)


def _check_soft_holds_hard(hard: np.ndarray, soft: np.ndarray, path: Path, conditions: list[str]) -> None:
    """``GTsoft`` is ``GThard`` plus the places near enough not to be wrong: every ``GThard`` entry
    must be in it. Otherwise the two are swapped or unrelated, and a soft-only "don't care" reference
    would be made of true matches; one line says which entry and the fix."""
    missing = hard & ~soft
    if not missing.any():
        return
    r, q = (int(i) for i in np.argwhere(missing)[0])
    if soft.sum() < hard.sum() and not (soft & ~hard).any():
        why = "GTsoft lies inside GThard, so the two look swapped"
    else:
        why = "GTsoft must hold every GThard entry (it is GThard plus the nearby places)"
    raise DatasetError(
        f"{path}: {int(missing.sum())} GThard entries are not in GTsoft (first: {conditions[0]} image {r}, "
        f"{conditions[1]} image {q}); {why} — save GTsoft = GThard | (near places), or leave GTsoft out")


def _shape_problem(shape: tuple, label: str, path: Path, n_r: int, n_q: int, conditions: list[str]) -> str | None:
    if tuple(shape) == (n_r, n_q):
        return None
    hint = (" — it looks transposed; save its transpose (rows = database images, columns = queries)"
            if tuple(shape) == (n_q, n_r) else "; check that the folders hold the images it was made for")
    return (f"{path}: {label} has shape {tuple(shape)}, but {conditions[0]}/ has {n_r} and "
            f"{conditions[1]}/ has {n_q} images, so it must be ({n_r}, {n_q}){hint}")


def _read_checked(fh, label: str, path: Path, n_r: int, n_q: int, conditions: list[str],
                  stored_bytes: int | None = None) -> np.ndarray:
    """One ``.npy`` stream: its header checked (shape against the image counts, a boolean or
    numeric dtype of at most 8 bytes, and, in an archive, a stored size that fits them) before the
    data is read."""
    try:
        version = np.lib.format.read_magic(fh)
        header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = header(fh)
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(f"cannot read {label} in {path}: {exc}") from None
    problem = _shape_problem(shape, label, path, n_r, n_q, conditions)
    if problem:
        raise DatasetError(problem)
    if dtype.hasobject or dtype.kind not in "biuf" or dtype.itemsize > 8:
        raise DatasetError(f"{path}: {label} has dtype {dtype}; save a boolean (or 0/1 integer) matrix")
    if stored_bytes is not None and stored_bytes > n_r * n_q * dtype.itemsize + 4096:
        raise DatasetError(f"{path}: {label} stores {stored_bytes} bytes, more than a ({n_r}, {n_q}) {dtype} matrix "
                           "needs; the archive is damaged or not what it claims — save it again with np.savez")
    need = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    try:
        raw = fh.read(need)
    except Exception as exc:  # noqa: BLE001 - a damaged archive member
        raise DatasetError(f"cannot read {label} in {path}: {exc}") from None
    if len(raw) != need:
        raise DatasetError(f"{path}: {label} is cut short ({len(raw)} of {need} bytes); save it again")
    return np.frombuffer(raw, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, label: str, path: Path, n_r: int, n_q: int,
                 conditions: list[str]) -> np.ndarray:
    """A ``GT.npz`` member through :func:`_read_checked`, decompressed only once its header passed."""
    try:
        fh = archive.open(info)
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(f"cannot read {label} in {path}: {exc}") from None
    with fh:
        return _read_checked(fh, label, path, n_r, n_q, conditions, stored_bytes=info.file_size)


def _as_bool_matrix(m: np.ndarray, label: str, path: Path, n_r: int, n_q: int, conditions: list[str]) -> np.ndarray:
    """``m`` as a boolean ``(n_r, n_q)`` matrix, or one line saying what is wrong with it."""
    m = np.asarray(m)
    problem = _shape_problem(m.shape, label, path, n_r, n_q, conditions)
    if problem:
        raise DatasetError(problem)
    if m.dtype != bool:
        if not np.isin(m, (0, 1)).all():
            raise DatasetError(f"{path}: {label} holds values other than 0/1 (true/false); save a boolean matrix")
        m = m.astype(bool)
    return m


@register_layout("vpr-tutorial", recognise=looks_like_gt_matrix, config=GtMatrixConfig,
                 doc="VPR_Tutorial GThard/GTsoft (Schubert et al. 2023); soft matches are never false positives",
                 layout="<database>/ <query>/ GT.npz or GThard.npy [GTsoft.npy]", priority=300)
def open_gt_matrix(spec: str, config: GtMatrixConfig) -> GtMatrixDataset:
    """The :class:`GtMatrixDataset` at ``spec`` with a :class:`~vprbench.datasets.configs.GtMatrixConfig`."""
    return GtMatrixDataset(spec, **vars(config))
