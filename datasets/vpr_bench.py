"""VPR-Bench format (Zaffar et al. 2021): ``query/``, ``ref/`` and ``ground_truth_new.npy``.

``ground_truth_new.npy`` is an object array of rows ``[query_index, [ref_indices…]]`` (read with a
restricted unpickler that admits NumPy arrays, numbers and lists only:
:func:`vprbench.store.object_arrays.load_npy`), one row for every query; ``[q, []]`` says on purpose that query ``q`` has no
true reference. Images are taken in natural numeric order. There is no training split.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.errors import DatasetError
from vprbench.plugins.dataset_registry import register_layout
from vprbench.store.object_arrays import UnsafeDataError, load_npy

from .base import ImageFileDataset, SplitSpec, content_digests
from .configs import VprBenchConfig
from .folder import list_images
from .name_alignment import note_text_order
from vprbench.scoring.ground_truth import GroundTruth

GT_FILE = "ground_truth_new.npy"


def looks_like_vpr_bench(root: Path) -> bool:
    return (root / "query").is_dir() and (root / "ref").is_dir() and (root / GT_FILE).is_file()


class VprBenchDataset(ImageFileDataset):
    """A VPR-Bench dataset folder; conditions are ``ref`` (reference) and ``query``.

    recall@N divides by every query (:attr:`recall_over` ``all``), as VPR-Bench's
    ``compute_RecallRateAtN`` does (``np.sum(matches) / total_queries``).
    """

    recall_over = "all"

    def __init__(self, root: str | Path, *, name: str | None = None, ordered: bool = True) -> None:
        super().__init__()
        self.ordered = bool(ordered)
        self.root = Path(root).expanduser()
        if not looks_like_vpr_bench(self.root):
            raise DatasetError(f"{self.root} is not a VPR-Bench dataset: it needs query/, ref/ and {GT_FILE}")
        self.name = name or self.root.name
        self.conditions = ["ref", "query"]
        self.files = {c: list_images(self.root / c, self.order_notes) for c in self.conditions}
        for c, f in self.files.items():
            if not f:
                raise DatasetError(f"{self.root / c} holds no images")
        self.split = SplitSpec()
        self.description = f"VPR-Bench format at {self.root}"
        self._gt = self._read_ground_truth()
        note_text_order(self.files, GT_FILE, self.order_notes)

    def source_fingerprint(self) -> dict[str, Any]:
        return {"root": str(self.root.resolve()),
                "files": {c: list(zip((p.name for p in f), content_digests(f))) for c, f in self.files.items()},
                "gt_sha256": self._gt_sha256}

    def condition_pairs(self, ordered: bool = False) -> list[tuple[str, str]]:
        return [("ref", "query")]

    def ground_truth(self, ref: str, query: str) -> GroundTruth:
        if (ref, query) != ("ref", "query"):
            raise DatasetError(f"dataset {self.name!r} (VPR-Bench format) has ground truth only for ref → query")
        return self._gt

    def info(self) -> dict[str, Any]:
        out = super().info()
        out["ground_truth"] = {"kind": "explicit", "file": GT_FILE}
        return out

    def _read_ground_truth(self) -> GroundTruth:
        """Rows ``[query_index, [ref_indices…]]``, exactly one per query, indices whole numbers in range."""
        path = self.root / GT_FILE
        n_q, n_r = len(self.files["query"]), len(self.files["ref"])
        try:
            data = path.read_bytes()
            raw = load_npy(data, str(path))  # an object array, read without running any code it names
        except UnsafeDataError as exc:
            raise DatasetError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001
            raise DatasetError(f"cannot read {path}: {exc}") from None
        self._gt_sha256 = hashlib.sha256(data).hexdigest()
        lists: list[Any] = [None] * n_q
        try:
            for row in raw:
                if len(row) != 2:
                    raise DatasetError(
                        f"{path}: the row for query {row[0]} has {len(row)} entries; a row is [query_index, "
                        "[ref_indices…]] (VPR-Bench reads the second entry only) — put every true reference in the "
                        "list of the second entry, e.g. [q, [r1, r2]]")
                q = _whole(row[0])
                if q is None:
                    raise DatasetError(f"{path}: query index {row[0]} is not a whole number; indices count images from 0")
                refs = np.atleast_1d(np.asarray(row[1], dtype=np.float64)).ravel()
                fractional = refs[~(np.isfinite(refs) & (refs == np.round(refs)))]
                if fractional.size:
                    raise DatasetError(
                        f"{path}: row for query {q} has reference index {float(fractional[0]):g}, not a whole number; "
                        "indices count images from 0"
                    )
                refs = refs.astype(np.int64)
                if not 0 <= q < n_q or (refs.size and (refs.min() < 0 or refs.max() >= n_r)):
                    raise DatasetError(
                        f"{path}: row for query {q} points outside {n_q} queries / {n_r} references; "
                        "check that query/ and ref/ hold the images the ground truth was made for"
                    )
                if lists[q] is not None:
                    raise DatasetError(f"{path}: query {q} has more than one row; keep one row per query")
                lists[q] = refs
        except DatasetError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise DatasetError(f"{path}: expected rows [query_index, [ref_indices…]], got {exc}") from None
        missing = [q for q, m in enumerate(lists) if m is None]
        if missing:
            shown = ", ".join(map(str, missing[:5])) + (", …" if len(missing) > 5 else "")
            raise DatasetError(
                f"{path}: no row for {len(missing)} of {n_q} queries ({shown}); add a row [q, [ref indices]] for "
                "each query, [q, []] for a query with no true reference"
            )
        return GroundTruth.explicit(lists, n_r)


def _whole(value: Any) -> int | None:
    """``value`` as an int when it is a whole number (``3``, ``3.0``), else ``None``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(number) or not number.is_integer():
        return None
    return int(number)


@register_layout("vpr-bench", recognise=looks_like_vpr_bench, config=VprBenchConfig, doc="VPR-Bench format (Zaffar et al. 2021)",
                 layout="query/ ref/ ground_truth_new.npy", priority=100)
def open_vpr_bench(spec: str, config: VprBenchConfig) -> VprBenchDataset:
    """The :class:`VprBenchDataset` at ``spec`` with a :class:`~vprbench.datasets.configs.VprBenchConfig`."""
    return VprBenchDataset(spec, **vars(config))
