"""``precomputed``: descriptors computed by any other tool, matched and scored like every method.

``--set precomputed.file=PATH`` names an HDF5 file (``vprbench export``'s matrix layout, or hloc's
global features) or an ``.npy`` matrix with ``--set precomputed.names=NAMES.txt`` (one image name
per line; default: the ``.npy`` path with ``.txt``); the layouts are in
:mod:`vprbench.store.descriptor_files`. Frames are matched by image name
(:meth:`vprbench.datasets.base.Dataset.image_names`: ``<condition>/<path in the condition's folder>``,
or ``<condition>/<frame index>`` for the synthetic routes), or by a stored name that ends with
``/<that name>`` (hloc's names are relative to whichever image folder it was given); no frame is
decoded. ``metric`` is the
distance to compare them with; ``auto`` takes the one the file records (``vprbench export`` does).

The descriptor cache is keyed by the file's content hash, so replacing the file re-reads it.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'precomputed': {"summary": 'Descriptors read from a file (HDF5 from vprbench export or hloc, or .npy + names), matched by image name.', "learned": False, "weights": None},
}

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method import METRICS, Method
from vprbench.plugins.method_registry import register_method


@dataclass
class PrecomputedConfig:
    """Attributes: ``file``: the descriptor file; ``names``: image names of an ``.npy`` file (text,
    one per line); ``metric``: ``l1``, ``l2``, ``cosine``, or ``auto`` (the file's ``metric`` attribute)."""

    file: str = ""
    names: str = ""
    metric: Literal["auto", "l1", "l2", "cosine"] = "auto"


@register_method("precomputed")
class Precomputed(Method):
    """Descriptors read from a file (HDF5 from vprbench export or hloc, or .npy + names), matched by image name."""

    config_class = PrecomputedConfig
    device_dependent = False
    reads_frames = False
    in_all = False  # needs a file: `--methods all` includes it only with --set precomputed.file=…

    def __init__(self, config=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        self._table: dict[str, int] | None = None
        self._file = None  # DescriptorRows: the file's names, its rows read when asked for
        self._attrs: dict = {}
        if not self.config.file:
            return
        if self.config.metric == "auto":
            from vprbench.store.descriptor_files import read_attrs

            try:
                metric = read_attrs(self.path).get("metric")
            except ConfigError as exc:
                raise ConfigError(f"precomputed.file: {exc}") from None
            if metric not in METRICS:
                raise ConfigError(f"precomputed: {self.path} records no distance metric; set one, e.g. "
                                  "--set precomputed.metric=l2 (or l1, cosine)")
            self.metric = str(metric)
        else:
            if not self.path.is_file():  # fail before work starts, not when the first cell is described
                raise ConfigError(f"precomputed.file={self.config.file}: {self.path} does not exist; give the "
                                  "descriptor file (vprbench export writes them)")
            self.metric = self.config.metric

    @property
    def path(self) -> Path:
        return Path(self.config.file).expanduser().resolve()

    @property
    def label(self) -> str:
        return f"precomputed ({Path(self.config.file).name})" if self.config.file else "precomputed"

    def prepare(self) -> None:
        if not self.config.file:
            raise MethodUnavailable("precomputed: no descriptor file; give one with --set precomputed.file=PATH "
                                    "(an .h5 from `vprbench export` or hloc, or an .npy with precomputed.names=…)")

    def _files(self) -> list[Path]:
        from vprbench.store.descriptor_files import HDF5_SUFFIXES

        files = [self.path]
        if self.path.suffix.lower() not in HDF5_SUFFIXES:
            names = Path(self.config.names).expanduser() if self.config.names else self.path.with_suffix(".txt")
            if names.is_file():
                files.append(names.resolve())
        return files

    def fingerprint(self, *, exclude: tuple[str, ...] = ()) -> str:
        """The base fingerprint plus the content hash of the file(s) (a cache can only change speed)."""
        base = super().fingerprint(exclude=exclude)
        if not self.config.file or not self.path.is_file():
            return base
        from vprbench.store.cache import cache_root
        from vprbench.store.atomic import file_digests

        digests = file_digests(self._files(), cache_root() / "file-hashes")
        return hashlib.sha256("/".join([base, *digests]).encode()).hexdigest()[:16]

    def _load(self) -> None:
        if self._table is not None:
            return
        from vprbench.store.descriptor_files import open_descriptors

        try:  # names and checks now, rows when described: a condition's rows, never the whole file
            found = open_descriptors(self.path, self.config.names or None)
        except ConfigError as exc:
            raise ConfigError(f"precomputed.file: {exc}") from None
        self._file, self._attrs = found, found.attrs
        self._table = {name: i for i, name in enumerate(found.names)}
        self._suffixes = None

    def _row(self, name: str) -> int | None:
        """The file's row of image ``name``: the name itself, else the one stored name that ends with
        ``/<name>`` — hloc names images relative to whichever folder it was given (``images/test/
        database/a/x.jpg`` when given the dataset root), vprbench relative to the condition's parent."""
        row = self._table.get(name)
        if row is not None:
            return row
        if self._suffixes is None:
            self._suffixes = {}
            for stored, i in self._table.items():
                parts = stored.split("/")
                for k in range(1, len(parts) - 1):
                    key = "/".join(parts[k:])
                    self._suffixes[key] = -1 if key in self._suffixes else i  # -1: two stored names end so
        row = self._suffixes.get(name)
        return row if row is not None and row >= 0 else None

    def describe_images(self, names: list[str]) -> np.ndarray:
        """Rows of the file for ``names``, in that order: ``(len(names), D)`` float32 (only these rows
        are read from the file).

        Raises:
            MethodError: images the file does not hold (how many, the first few, the file, and
                names it does hold, so a naming mismatch shows at once).
        """
        self._load()
        rows = [self._row(n) for n in names]
        missing = [n for n, r in zip(names, rows) if r is None]
        if missing:
            held = ", ".join(list(self._table)[:2])
            raise MethodError(
                f"precomputed: {len(missing)} of {len(names)} images are not in {self.path} (first: "
                f"{', '.join(missing[:3])}); it holds {len(self._table)} names such as {held}. Names are "
                "<condition>/<path in the condition's folder>, or any path ending so (synthetic routes: "
                "<condition>/<frame index, 6 digits>); export this "
                "dataset's descriptors with `vprbench export RUN` or rename the file's entries")
        return self._file.rows(rows)

    def describe(self, frames: np.ndarray) -> np.ndarray:
        raise MethodError("precomputed looks descriptors up by image name (describe_images), not from pixels")
