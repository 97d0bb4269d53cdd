"""Descriptor files other tools can read and write: HDF5 (``vprbench export``, hloc) and ``.npy``.

Layouts read by :func:`open_descriptors` (and so by the ``precomputed`` method):

* **matrix** (what :func:`write_descriptors` writes): root datasets ``names`` ``(N,)`` UTF-8
  strings and ``descriptors`` ``(N, D)`` float32, row ``i`` belonging to ``names[i]``; file
  attributes ``metric``, ``method``, ``dataset`` and the fingerprints they came from. One matrix
  and one names array rather than hloc's one group per image: a Nordland traversal has 18,000
  frames, and 18,000 HDF5 objects take seconds to write and read and inflate the file's metadata,
  where one matrix is a single contiguous read (``h5py.File(p)["descriptors"][:]``, or
  ``np.asarray``). Names follow hloc's convention (``/``-separated paths relative to the image
  folder, ``<condition>/<path in the condition's folder>``, sub-folders kept), so the two kinds of
  file name images alike; ``precomputed`` also finds an hloc name given relative to a folder
  further up (``images/test/database/a/x.jpg`` for ``database/a/x.jpg``).
* **hloc global features** (``hloc.extract_features`` with a global model such as NetVLAD): one
  group per image name, holding a ``global_descriptor`` dataset ``(D,)``.
* **.npy**: an ``(N, D)`` array with a text file of ``N`` image names, one per line.

h5py is imported only when an HDF5 file is read or written.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from vprbench.errors import ConfigError
from vprbench.store.atomic import atomic_write

HDF5_SUFFIXES = (".h5", ".hdf5")
HLOC_KEY = "global_descriptor"


@dataclass
class DescriptorRows:
    """A descriptor file opened for reading rows on demand: its names and attributes read and
    checked (:func:`_check`), its matrix only where :meth:`rows` asks.

    Attributes:
        names: ``N`` image names, unique.
        dim: ``D``, the descriptor size.
        attrs: the file's attributes (``metric``, ``method``, … where it has them).
        layout: ``"matrix"``, ``"hloc"`` or ``"npy"``.
    """

    names: list[str]
    dim: int
    attrs: dict[str, Any]
    layout: str
    read: Callable[[np.ndarray], np.ndarray]  # sorted unique row indices -> (n, D) in their order

    def rows(self, index: list[int] | np.ndarray) -> np.ndarray:
        """Rows ``index`` (any order, repeats allowed) as ``(len(index), D)`` float32: only those rows
        are read from the file (a matrix file's contiguous runs one read each)."""
        index = np.asarray(index, dtype=np.int64)
        wanted, where = np.unique(index, return_inverse=True)
        found = np.asarray(self.read(wanted), dtype=np.float32)
        return found if len(wanted) == len(index) and np.array_equal(wanted, index) else found[where]


def open_descriptors(path: str | Path, names_file: str | Path | None = None) -> DescriptorRows:
    """Open any layout of the module docstring (by suffix and content) for :meth:`DescriptorRows.rows`,
    checked, without reading its matrix: a matrix HDF5 file is read a requested run of rows at a
    time, an ``.npy`` file is memory-mapped; the hloc layout (one small dataset per image) is read
    whole.

    Raises:
        ConfigError: the file is missing, unreadable, of none of these layouts, or its names and
            rows disagree (the message names the file and the fix).
    """
    path = _existing(path)
    if path.suffix.lower() == ".npy":
        return _open_npy(path, names_file)
    if path.suffix.lower() not in HDF5_SUFFIXES:
        raise ConfigError(f"descriptor file {path}: unknown type {path.suffix!r}; use .h5/.hdf5 or .npy")
    import h5py

    found: dict[str, np.ndarray] = {}
    try:
        with h5py.File(path, "r") as f:
            attrs = _attrs(f)
            matrix = isinstance(f.get("names"), h5py.Dataset) and isinstance(f.get("descriptors"), h5py.Dataset)
            if matrix:
                names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["names"][()]]
                shape, dtype = f["descriptors"].shape, f["descriptors"].dtype
            else:
                def visit(name: str, obj: Any) -> None:
                    if isinstance(obj, h5py.Dataset) and name.rsplit("/", 1)[-1] == HLOC_KEY:
                        found[name.rsplit("/", 1)[0] if "/" in name else ""] = np.asarray(obj[()]).reshape(-1)

                f.visititems(visit)
    except OSError as exc:
        raise ConfigError(f"descriptor file {path} is not a readable HDF5 file ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"descriptor file {path}: its image names are not UTF-8 ({exc}); write them as UTF-8 "
                          "strings") from None
    if matrix:
        _check(names, shape, dtype, f"{path}")
        return DescriptorRows(names, int(shape[1]), attrs, "matrix", lambda rows: _hdf5_rows(path, rows))
    if not found:
        raise ConfigError(f"descriptor file {path} holds neither 'names' + 'descriptors' datasets "
                          f"(vprbench export) nor '{HLOC_KEY}' datasets (hloc global features)")
    dims = {v.shape[0] for v in found.values()}
    if len(dims) != 1:
        raise ConfigError(f"descriptor file {path}: the {HLOC_KEY} datasets have different lengths "
                          f"({', '.join(map(str, sorted(dims)))}); one descriptor size per file")
    array = np.stack(list(found.values()))
    _check(list(found), array.shape, array.dtype, f"{path}")
    return DescriptorRows(list(found), int(array.shape[1]), attrs, "hloc", lambda rows: array[rows])


def _hdf5_rows(path: Path, rows: np.ndarray) -> np.ndarray:
    """Rows ``rows`` (sorted, unique) of the ``descriptors`` matrix of ``path``: ``(n, D)`` float32,
    each run of consecutive rows one read (float32 straight into the result; another type through
    NumPy's conversion to float32)."""
    import h5py

    with h5py.File(path, "r") as f:
        dset = f["descriptors"]
        out = np.empty((len(rows), dset.shape[1]), np.float32)
        breaks = np.flatnonzero(np.diff(rows) != 1) + 1
        for a, b in zip(np.r_[0, breaks], np.r_[breaks, len(rows)]):
            source = np.s_[int(rows[a]):int(rows[b - 1]) + 1]
            if dset.dtype == np.float32 and b > a:
                dset.read_direct(out, source_sel=source, dest_sel=np.s_[a:b])
            else:
                out[a:b] = dset[source]
    return out


def write_descriptors(path: Path, names: list[str], descriptors: np.ndarray, attrs: dict[str, Any] | None = None) -> Path:
    """Write the matrix layout (module docstring) atomically: ``names`` ``(N,)``, ``descriptors`` ``(N, D)``."""
    import h5py

    descriptors = np.asarray(descriptors, dtype=np.float32)
    if descriptors.ndim != 2 or len(descriptors) != len(names):
        raise ValueError(f"{len(names)} names for descriptors of shape {descriptors.shape}")
    path = Path(path)
    with atomic_write(path, "w+b") as fh:  # h5py reads back what it writes: the handle must be readable
        with h5py.File(fh, "w") as f:
            f.create_dataset("names", data=np.array(names, dtype=object), dtype=h5py.string_dtype())
            f.create_dataset("descriptors", data=descriptors)
            for key, value in (attrs or {}).items():
                f.attrs[key] = value
    return path


def read_attrs(path: str | Path) -> dict[str, Any]:
    """The attributes of an HDF5 descriptor file without reading its descriptors (``{}`` for .npy).

    Raises:
        ConfigError: the file is missing or not readable HDF5.
    """
    path = _existing(path)
    if path.suffix.lower() not in HDF5_SUFFIXES:
        return {}
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return _attrs(f)
    except OSError as exc:
        raise ConfigError(f"descriptor file {path} is not a readable HDF5 file ({exc})") from None


def _existing(path: str | Path) -> Path:
    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"descriptor file {path} does not exist; give an .h5 file (vprbench export, hloc) "
                          "or an .npy file with --set precomputed.names=NAMES.txt")
    return path


def _attrs(f: Any) -> dict[str, Any]:
    """An open HDF5 file's attributes, byte strings as text."""
    return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}


def _open_npy(path: Path, names_file: str | Path | None) -> DescriptorRows:
    names_path = Path(names_file).expanduser() if names_file else path.with_suffix(".txt")
    if not names_path.is_file():
        raise ConfigError(f"descriptor file {path} is .npy and needs its image names, one per line: {names_path} "
                          "does not exist; give it with --set precomputed.names=NAMES.txt")
    try:
        array = np.load(path, allow_pickle=False, mmap_mode="r")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"descriptor file {path} is not a readable .npy array ({exc})") from None
    try:  # utf-8-sig: a byte-order mark (Windows editors) is no part of the first image's name
        text = names_path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"image names {names_path} (for {path}) are not readable UTF-8 text ({exc}); save them "
                          "as UTF-8, one name per line") from None
    names = [line.strip() for line in text.splitlines() if line.strip()]
    _check(names, array.shape, array.dtype, f"{path} with names {names_path}")
    return DescriptorRows(names, int(array.shape[1]), {}, "npy", lambda rows: array[rows])


def _check(names: list[str], shape: tuple[int, ...], dtype: np.dtype, where: str) -> None:
    """The checks of every layout: ``(N, D)`` with ``D > 0``, one unique name per row, real numbers."""
    if len(shape) != 2 or shape[1] == 0:
        raise ConfigError(f"descriptor file {where}: descriptors must be (N, D) with D > 0, got shape "
                          f"{tuple(shape)}")
    if len(names) != shape[0]:
        raise ConfigError(f"descriptor file {where}: {len(names)} names for {shape[0]} descriptor "
                          "rows; give one name per row")
    dup = next((n for n, count in Counter(names).items() if count > 1), None)
    if dup is not None:
        raise ConfigError(f"descriptor file {where}: image name {dup!r} appears more than once; names must be unique")
    if not np.issubdtype(dtype, np.number) or np.issubdtype(dtype, np.complexfloating):
        raise ConfigError(f"descriptor file {where}: descriptors are {dtype}, not real numbers; "
                          "save float32 (or integer) descriptors")
