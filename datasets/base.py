"""The dataset abstraction: named traversals of one route, a train/test split, ground truth.

A :class:`Dataset` subclass says which conditions it has, how many frames each traversal holds,
how to load frames (``_load_frames``) and, optionally, per-frame positions. The base class does
the rest: the split, resizing to what a method asks for, grayscale conversion, in-memory and
on-disk caching of uint8 frames, ground truth, and the :class:`~vprbench.TrainSet`.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np

from vprbench.store.cache import cache_root, cache_writable, fingerprint, load_array, save_array
from vprbench.store.atomic import file_digests, locked
from vprbench.store.path_names import cache_component
from vprbench.errors import DatasetError
from vprbench.plugins.method import TrainSet
from vprbench.stages import stage

from vprbench.scoring.ground_truth import GroundTruth

from .image_files import load_image_files_sizes, to_color_mode
from .frame_groups import cached_frames_at, load_group

Split = Literal["train", "test"]


@dataclass
class SplitSpec:
    """Which frames of every traversal are for training and which for testing.

    ``test_frames``: the *last* ``test_frames`` frames (at least 1) are the test split (``None``: all
    frames). ``train_frames``: the *first* ``train_frames`` frames (0 or more) are the training split
    (``None``: every frame before the test split). The two never overlap; :meth:`indices` checks all this.
    """

    train_frames: int | None = None
    test_frames: int | None = None

    def indices(self, n: int, split: Split, owner: str) -> np.ndarray:
        """Frame indices ``(N,)`` int64 of ``split`` in a traversal of ``n`` frames.

        Raises:
            DatasetError: ``test_frames`` < 1 or more than ``n``, ``train_frames`` < 0, or the two
                overlap (names ``owner``).
        """
        test_n = n if self.test_frames is None else int(self.test_frames)
        if test_n <= 0:
            raise DatasetError(f"{owner}: test_frames={test_n} must be at least 1 (or unset for every frame)")
        if test_n > n:
            raise DatasetError(f"{owner}: test_frames={test_n} but the traversal has {n} frames; lower test_frames")
        if self.train_frames is not None and int(self.train_frames) < 0:
            raise DatasetError(
                f"{owner}: train_frames={int(self.train_frames)} is negative; use 0 or more (or unset for every "
                "frame before the test split)"
            )
        test_start = n - test_n
        if split == "test":
            return np.arange(test_start, n)
        train_n = test_start if self.train_frames is None else int(self.train_frames)
        if train_n > test_start:
            raise DatasetError(
                f"{owner}: train_frames={train_n} would overlap the last {test_n} test frames "
                f"(only {test_start} frames come before them); lower train_frames or test_frames"
            )
        return np.arange(0, train_n)


def _relative(path: Path, folder: Path | None) -> str:
    """``path`` relative to ``folder`` with ``/`` separators (its file name without a folder)."""
    return Path(path).relative_to(folder).as_posix() if folder is not None else Path(path).name


def content_digests(paths: Sequence[Path]) -> list[str]:
    """Content hashes (SHA-256) of image files, memoised in the cache by a stat signature that
    any replacement of a file changes (see :func:`vprbench.store.atomic.file_digests`)."""
    return file_digests(list(paths), cache_root() / "file-hashes")



class Dataset:
    """A named set of traversals of the same route, one per condition.

    Subclasses set ``name``, ``conditions`` and ``split`` in ``__init__`` and implement
    :meth:`n_frames`, :meth:`_load_frames` and :meth:`source_fingerprint`. Where frames have
    positions, override :meth:`positions` and set ``radius``; otherwise ground truth is
    index-aligned with ``tolerance`` frames.
    """

    name: str = ""
    conditions: list[str]
    split: SplitSpec
    tolerance: int = 0
    radius: float | None = None
    description: str = ""
    #: Whether a traversal's frames are in route order, so that sequence matching (SeqSLAM) means
    #: something; retrieval layouts (images in no particular order) set it false.
    ordered: bool = True
    #: recall@N's denominator that this layout's own community publishes (``metrics.recall_over =
    #: "layout"``): ``matchable`` (the queries with a true match) or ``all`` (every query).
    recall_over: str = "matchable"

    def __init__(self) -> None:
        self._memory: dict[tuple, np.ndarray] = {}
        self.use_disk_cache = True
        self.order_notes: list[str] = []  # human-readable notes on frame order/reference/sizes, for the run log

    # ------------------------------------------------------------------------ subclass contract
    def n_frames(self, condition: str) -> int:
        raise NotImplementedError

    def _load_frames(self, condition: str, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Frames ``indices`` of ``condition`` as ``(N, H, W, 3)`` RGB uint8 resized to ``size``."""
        raise NotImplementedError

    def source_fingerprint(self) -> dict[str, Any]:
        """What identifies the frames (file list and sizes, generator parameters…)."""
        raise NotImplementedError

    def positions(self, condition: str) -> np.ndarray | None:
        """Per-frame positions ``(N,)`` or ``(N, 2)`` in metres, or ``None`` (index-aligned)."""
        return None

    def _load_split_frames(self, condition: str, split: Split, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Like :meth:`_load_frames`, for layouts whose splits are separate files (``indices`` are
        then those of :meth:`indices`); the default ignores ``split``."""
        return self._load_frames(condition, indices, size)

    def _load_frames_sizes(self, condition: str, indices: np.ndarray, sizes: list[tuple[int, int]]) -> list[np.ndarray]:
        """:meth:`_load_frames` at each of ``sizes`` (overridden where one decode serves every size)."""
        return [self._load_frames(condition, indices, size) for size in sizes]

    def _load_split_frames_sizes(self, condition: str, split: Split, indices: np.ndarray, sizes: list) -> list[np.ndarray]:
        if type(self)._load_split_frames is Dataset._load_split_frames:  # not a layout with split files
            return self._load_frames_sizes(condition, indices, sizes)
        return [self._load_split_frames(condition, split, indices, size) for size in sizes]

    def train_conditions(self) -> list[str]:
        """The conditions of the training split (default: every condition)."""
        return list(self.conditions)

    def unavailable_matchers(self) -> dict[str, str]:
        """Matchers that cannot mean anything on this dataset → why (with the fix).

        SeqSLAM follows trajectories through consecutive frames, so it needs frames in route order.
        """
        if self.ordered:
            return {}
        return {"seqslam": (f"dataset {self.name!r} is a retrieval layout whose frames are in no route order, "
                            "so sequence matching does not apply; single-image matching is scored (if its frames "
                            "are in route order, declare it with --set dataset.ordered=true)")}

    def test_frames_at(self, condition: str, local: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """A few test frames by index within the test split, ``(N, H, W, 3)`` RGB uint8 at ``size`` (W, H), for
        pictures: resized from a cached copy of the split at least that large, else decoded (not cached)."""
        if (shown := cached_frames_at(self, condition, "test", local, tuple(size))) is not None:
            return shown
        idx = self.indices(condition, "test")[np.asarray(local, dtype=np.int64)]
        return self._load_split_frames(condition, "test", idx, tuple(size))

    # ---------------------------------------------------------------------------------- derived
    def fingerprint(self) -> str:
        """Identity of the frames, split and conditions (computed once per dataset object)."""
        if getattr(self, "_fingerprint", None) is None:
            self._fingerprint = fingerprint({"source": self.source_fingerprint(), "split": vars(self.split),
                                             "conditions": self.conditions, "class": type(self).__name__})
        return self._fingerprint

    def indices(self, condition: str, split: Split) -> np.ndarray:
        self._check_condition(condition)
        return self.split.indices(self.n_frames(condition), split, f"dataset {self.name!r} ({condition})")

    def image_names(self, condition: str, split: Split) -> list[str]:
        """Names of the frames of one traversal's split, in frame order: ``<condition>/<path relative
        to the condition's folder>`` for datasets of image files (hloc's convention: paths relative
        to the image folder, ``/``-separated, sub-folders kept — ``database/a/x.jpg``), else
        ``<condition>/<frame index, 6 digits>``. Unique within the dataset; exported descriptor
        files and the ``precomputed`` method match frames by these names."""
        files = getattr(self, "files", None)
        idx = self.indices(condition, split)
        if isinstance(files, dict) and condition in files:
            folder = self.condition_folder(condition)
            return [f"{condition}/{_relative(files[condition][i], folder)}" for i in idx]
        return [f"{condition}/{i:06d}" for i in idx]

    def condition_folder(self, condition: str) -> Path | None:
        """The folder a condition's image files are listed under, where they may sit in sub-folders
        (``None``: every file lies directly in its condition's folder, so its name is its path)."""
        return None

    def has_train(self) -> bool:
        try:
            conditions = self.train_conditions()
            return bool(conditions) and all(len(self.indices(c, "train")) > 0 for c in conditions)
        except DatasetError:
            return False

    def cache_frames(self, wanted, run_groups=None) -> list:
        """Put the ``(split, (W, H), color)`` frames a run will ask for in the frame cache, each
        traversal split decoded (or rendered) once for all its sizes (:mod:`.frame_groups`); a
        later :meth:`frames` reads them from there. Changes nothing without a writable disk cache
        (each size is then decoded when asked for).

        ``run_groups``: ``None`` renders here, one traversal split after another, and leaves a split
        wanted at one size only to :meth:`frames`; else a callable taking the whole
        :meth:`frame_plan` (every split, one size or more), which runs each entry's
        :meth:`cache_group` where it likes (the ``--jobs`` workers) and returns what it returns.
        """
        if not self.use_disk_cache or not cache_writable():
            return []
        plan = self.frame_plan(wanted, every_split=run_groups is not None)
        if run_groups is not None:
            return run_groups(plan)
        for condition, split, group in plan:
            self.cache_group(condition, split, group)
        return []

    def frame_plan(self, wanted, every_split: bool = False) -> list[tuple[str, str, list]]:
        """``(condition, split, [((W, H), color), …])`` for each traversal split of ``wanted``
        (``(split, (W, H), color)`` triples), in condition order, training splits first where
        wanted first; a split wanted at one size only is left out unless ``every_split``. The
        entries are independent: each renders (or decodes) its own frames into its own files."""
        groups: dict[str, list[tuple[tuple[int, int], str]]] = {}
        for split, size, color in wanted:
            group = groups.setdefault(split, [])
            if (tuple(size), color) not in group:
                group.append((tuple(size), color))
        return [(c, split, group) for split, group in groups.items() if every_split or len(group) >= 2
                for c in (self.conditions if split == "test" else self.train_conditions())]

    def cache_group(self, condition: str, split: Split, group: list) -> None:
        """One :meth:`frame_plan` entry: ``condition``'s ``split`` at every size of ``group`` in the
        frame cache (files already there are read, not made again; each is written atomically)."""
        with stage("frames"):
            load_group(self, condition, split, group, lambda sz, col: self._frame_path(condition, split, sz, col))

    def frames(self, condition: str, split: Split, size: tuple[int, int], color: str = "rgb") -> np.ndarray:
        """Frames of one traversal's split: ``(N, H, W, C)`` uint8, ``size=(W, H)``, C=3 rgb / 1 gray.

        Cached in memory and under the cache folder (keyed by the dataset fingerprint, which
        covers the frames' content); a cached file of the wrong shape or dtype is recomputed. The
        array is read-only: it is shared by every caller (methods get their own copy).
        """
        key = (condition, split, tuple(size), color)
        if key in self._memory:
            return self._memory[key]
        with stage("frames"):
            arr = self._frames_from_cache_or_source(condition, split, size, color)
        arr.flags.writeable = False
        self._memory[key] = arr
        return arr

    def frames_at(self, condition: str, split: Split, local: np.ndarray, size: tuple[int, int],
                  color: str = "rgb") -> np.ndarray:
        """Rows ``local`` (indices within the split) of :meth:`frames`, the same bytes: ``(n, H, W, C)``
        uint8, a new writable array. Taken from the split in memory or in the frame cache where it
        is there, else only these frames are decoded (or rendered)."""
        local = np.asarray(local, dtype=np.int64)
        key = (condition, split, tuple(size), color)
        cached = self.use_disk_cache and cache_writable() and self._frame_path(condition, split, tuple(size), color).is_file()
        if key in self._memory or cached:
            return self.frames(condition, split, size, color)[local].copy()
        with stage("frames"):
            return self._decode(condition, self.indices(condition, split)[local], tuple(size), color, split)

    def _frame_path(self, condition: str, split: Split, size: tuple[int, int], color: str) -> Path:
        return (cache_root() / "frames" / f"{cache_component(self.name)}-{self.fingerprint()}"
                / f"{cache_component(condition)}-{split}-{size[0]}x{size[1]}-{color}.npy")

    def _frames_from_cache_or_source(self, condition: str, split: Split, size: tuple[int, int], color: str) -> np.ndarray:
        path = self._frame_path(condition, split, size, color)
        idx = self.indices(condition, split)
        expected = (len(idx), size[1], size[0], 1 if color == "gray" else 3)
        if not self.use_disk_cache or not cache_writable():
            arr = self._decode(condition, idx, size, color, split)
        else:
            with locked(path):  # two runs on one cache: the second waits and reads the first's frames
                arr = load_array(path, shape=expected, dtype=np.uint8)
                if arr is None:
                    arr = self._decode(condition, idx, size, color, split)
                    save_array(path, arr)
        return arr

    def _decode(self, condition: str, idx: np.ndarray, size: tuple[int, int], color: str,
                split: Split = "test") -> np.ndarray:
        return self._to_color(self._load_split_frames(condition, split, idx, tuple(size)), color)

    @staticmethod
    def _to_color(arr: np.ndarray, color: str) -> np.ndarray:  # (N, H, W, 3) RGB → ``color`` mode, contiguous uint8
        if color == "gray":
            arr = np.stack([to_color_mode(f, "gray") for f in arr]) if len(arr) else arr[..., :1]
        return np.ascontiguousarray(arr, dtype=np.uint8)

    def ground_truth(self, ref: str, query: str) -> GroundTruth:
        """Ground truth between the test splits of ``ref`` and ``query``."""
        ri, qi = self.indices(ref, "test"), self.indices(query, "test")
        rp, qp = self.positions(ref), self.positions(query)
        if rp is not None and qp is not None and self.radius is not None:
            return GroundTruth.from_positions(np.asarray(rp)[ri], np.asarray(qp)[qi], self.radius)
        n_r, n_q = self.n_frames(ref), self.n_frames(query)
        if n_r != n_q:
            raise DatasetError(
                f"dataset {self.name!r}: traversals {ref!r} ({n_r} frames) and {query!r} ({n_q} frames) have unequal "
                "lengths, but ground truth is index-aligned; give every condition the same frames, or supply "
                "per-frame positions (positions.csv) with a radius"
            )
        return GroundTruth.aligned(len(ri), len(qi), self.tolerance)

    def condition_pairs(self, ordered: bool = False) -> list[tuple[str, str]]:
        """(reference, query) pairs: every unordered pair with the first-named condition as reference
        (the paper's protocol), or every ordered pair."""
        if ordered:
            return list(itertools.permutations(self.conditions, 2))
        return list(itertools.combinations(self.conditions, 2))

    def train_set(self, size: tuple[int, int], color: str = "rgb") -> TrainSet:
        """Training frames of every condition, with condition labels and place indices."""
        if not self.has_train():
            raise DatasetError(
                f"dataset {self.name!r} has no training frames (test_frames covers every frame); "
                "set test_frames/train_frames for it, e.g. --set dataset.test_frames=1000"
            )
        frames, labels, places = [], [], []
        conditions = self.train_conditions()
        aligned = all(self.positions(c) is None for c in conditions)
        for k, c in enumerate(conditions):
            f = self.frames(c, "train", size, color)
            idx = self.indices(c, "train")
            frames.append(f)
            labels.append(np.full(len(f), k, dtype=np.int64))
            places.append(self.train_places(c, idx) if not aligned else idx.astype(np.int64))
        place_arr = None if any(p is None for p in places) else np.concatenate(places)
        return TrainSet(np.concatenate(frames), np.concatenate(labels), conditions, place_arr, self.name)

    def train_places(self, condition: str, indices: np.ndarray) -> np.ndarray | None:
        """Place index of training frames for datasets with positions (``None``: unknown)."""
        return None

    def info(self) -> dict[str, Any]:
        """Summary for ``run.json`` and ``vprbench list``."""
        out: dict[str, Any] = {
            "name": self.name,
            "class": type(self).__name__,
            "conditions": list(self.conditions),
            "frames": {c: self.n_frames(c) for c in self.conditions},
            "split": vars(self.split),
            "fingerprint": self.fingerprint(),
            "description": self.description,
        }
        if self.radius is not None and any(self.positions(c) is not None for c in self.conditions):
            out["ground_truth"] = {"kind": "positions", "radius_m": self.radius}
        else:
            out["ground_truth"] = {"kind": "aligned", "tolerance_frames": self.tolerance}
        out["ordered"] = self.ordered
        return out

    def _check_condition(self, condition: str) -> None:
        if condition not in self.conditions:
            raise DatasetError(f"dataset {self.name!r} has no condition {condition!r}; it has {', '.join(self.conditions)}")


class ImageFileDataset(Dataset):
    """A dataset whose frames are image files: ``self.files`` maps each condition to its image
    paths in frame order (the folder, VPR-Bench, VPR-datasets-downloader and VPR_Tutorial kinds)."""

    files: dict[str, list[Path]]

    def n_frames(self, condition: str) -> int:
        self._check_condition(condition)
        return len(self.files[condition])

    def _load_frames(self, condition: str, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        return self._load_frames_sizes(condition, indices, [size])[0]

    def _load_frames_sizes(self, condition: str, indices: np.ndarray, sizes: list[tuple[int, int]]) -> list[np.ndarray]:
        return load_image_files_sizes([self.files[condition][i] for i in indices], sizes,
                                      desc=f"load {self.name}/{condition}", notes=self.order_notes)
