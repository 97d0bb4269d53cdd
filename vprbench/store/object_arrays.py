""".npy files that hold object arrays, read without running code.

Some formats of the field store Python objects in ``.npy`` files — VPR-Bench's
``ground_truth_new.npy`` is an object array of rows ``[query_index, [ref indices…]]`` — and NumPy
reads those only with ``np.load(allow_pickle=True)``, which runs whatever the pickle names (an
object whose ``__reduce__`` calls ``os.system`` runs it). :func:`load_npy` reads them with an
unpickler that admits only what such an array is made of — NumPy arrays, dtypes and scalars
(whose reconstruction builds arrays from bytes), plus the ints, floats, strings, lists, tuples
and dicts pickle builds without naming any global — and refuses everything else, in one line
naming the file and the global it asked for. Arrays of plain dtypes are read with
``allow_pickle=False`` as usual.
"""
from __future__ import annotations

import io
import pickle
from typing import Any

import numpy as np


class UnsafeDataError(ValueError):
    """A data file asks to run code (names the file and what it asked for)."""


def numpy_pickle_globals() -> dict[tuple[str, str], Any]:
    """``{(module, name): object}`` of what pickled NumPy arrays, scalars and dtypes name, under
    both spellings (``numpy.core`` written by numpy 1.x, ``numpy._core`` by 2.x): array
    reconstruction from bytes and dtype construction, nothing that can run code. Also what a
    checkpoint may hold (:func:`vprbench.store.checkpoints.load_checkpoint`)."""
    try:
        from numpy._core import multiarray, numeric  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray, numeric
    out: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for package in ("numpy.core", "numpy._core"):
        out[(f"{package}.multiarray", "_reconstruct")] = multiarray._reconstruct
        out[(f"{package}.multiarray", "scalar")] = multiarray.scalar
        out[(f"{package}.numeric", "_frombuffer")] = numeric._frombuffer
    for name in dir(np.dtypes):  # dtype classes (numpy >= 1.25 may pickle them by name)
        if name.endswith("DType"):
            out[("numpy.dtypes", name)] = getattr(np.dtypes, name)
    return out


class _ArrayUnpickler(pickle.Unpickler):
    """Resolves only the globals of :func:`numpy_pickle_globals`; every other one is refused."""

    def __init__(self, file: io.BytesIO, label: str) -> None:
        super().__init__(file)
        self.label, self.allowed = label, numpy_pickle_globals()

    def find_class(self, module: str, name: str) -> Any:
        found = self.allowed.get((module, name))
        if found is None:
            raise UnsafeDataError(f"{self.label} asks to load {module}.{name} while it is read, which a data file never "
                                  "needs (it could run code); refused — replace the file with one holding only "
                                  "numbers, lists and NumPy arrays")
        return found

    def persistent_load(self, pid: Any) -> Any:  # pragma: no cover - no pickle of ours uses it
        raise UnsafeDataError(f"{self.label} holds a persistent reference, which a data file never needs; refused")


def load_npy(data: bytes, label: str) -> np.ndarray:
    """The array in the ``.npy`` bytes ``data``; object arrays through the restricted unpickler.

    Args:
        label: how errors name the file (its path).

    Raises:
        UnsafeDataError: the pickle names a global outside the allowed set (nothing of it ran).
        ValueError: not an ``.npy`` file, or damaged.
    """
    fh = io.BytesIO(data)
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise ValueError(f"{label}: unsupported .npy version {version}")
    if not dtype.hasobject:
        return np.load(io.BytesIO(data), allow_pickle=False)
    try:
        array = _ArrayUnpickler(fh, label).load()
    except UnsafeDataError:
        raise
    except Exception as exc:  # noqa: BLE001 - truncated or damaged pickle
        raise ValueError(f"{label}: damaged object array ({type(exc).__name__}: {exc})") from None
    if not isinstance(array, np.ndarray) or tuple(array.shape) != tuple(shape):
        raise ValueError(f"{label}: the stored array does not match its header {tuple(shape)}")
    return array
