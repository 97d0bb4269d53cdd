"""VPR-Bench format (Zaffar et al. 2021): ``query/``, ``ref/`` and ``ground_truth_new.npy``.

``ground_truth_new.npy`` is an object array of rows ``[query_index, [ref_indices…]]`` (loaded with
``allow_pickle=True``). Images are taken in natural numeric order. There is no training split.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vprbench.errors import DatasetError

from .base import Dataset, SplitSpec, load_image_files
from .folder import list_images
from .ground_truth import GroundTruth

GT_FILE = "ground_truth_new.npy"


def looks_like_vpr_bench(root: Path) -> bool:
    return (root / "query").is_dir() and (root / "ref").is_dir() and (root / GT_FILE).is_file()


class VprBenchDataset(Dataset):
    """A VPR-Bench dataset folder; conditions are ``ref`` (reference) and ``query``."""

    def __init__(self, root: str | Path, *, name: str | None = None, **unknown: Any) -> None:
        super().__init__()
        if unknown:
            raise DatasetError(f"VPR-Bench dataset {root}: unknown parameter(s) {', '.join(sorted(unknown))}; known: name")
        self.root = Path(root).expanduser()
        if not looks_like_vpr_bench(self.root):
            raise DatasetError(f"{self.root} is not a VPR-Bench dataset: it needs query/, ref/ and {GT_FILE}")
        self.name = name or self.root.name
        self.conditions = ["ref", "query"]
        self.files = {c: list_images(self.root / c) for c in self.conditions}
        for c, f in self.files.items():
            if not f:
                raise DatasetError(f"{self.root / c} holds no images")
        self.split = SplitSpec()
        self.description = f"VPR-Bench format at {self.root}"
        self._gt = self._read_ground_truth()

    def n_frames(self, condition: str) -> int:
        self._check_condition(condition)
        return len(self.files[condition])

    def _load_frames(self, condition: str, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        return load_image_files([self.files[condition][i] for i in indices], size, desc=f"load {self.name}/{condition}")

    def source_fingerprint(self) -> dict[str, Any]:
        return {"root": str(self.root.resolve()),
                "files": {c: [(p.name, p.stat().st_size) for p in f] for c, f in self.files.items()},
                "gt_size": (self.root / GT_FILE).stat().st_size}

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
        path = self.root / GT_FILE
        n_q, n_r = len(self.files["query"]), len(self.files["ref"])
        try:
            raw = np.load(path, allow_pickle=True)
        except Exception as exc:  # noqa: BLE001
            raise DatasetError(f"cannot read {path}: {exc}") from None
        lists: list[Any] = [[] for _ in range(n_q)]
        try:
            for row in raw:
                q = int(row[0])
                refs = np.atleast_1d(np.asarray(row[1], dtype=np.int64))
                if not 0 <= q < n_q or (refs.size and (refs.min() < 0 or refs.max() >= n_r)):
                    raise DatasetError(
                        f"{path}: row for query {q} points outside {n_q} queries / {n_r} references; "
                        "check that query/ and ref/ hold the images the ground truth was made for"
                    )
                lists[q] = refs
        except DatasetError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise DatasetError(f"{path}: expected rows [query_index, [ref_indices…]], got {exc}") from None
        return GroundTruth.explicit(lists, n_r)
