"""Where caches live, how their keys are made, and how entries are written and read back.

Descriptor, frame and checkpoint caches sit under :func:`cache_root` (``$VPRBENCH_CACHE``, else
``~/.cache/vprbench``). Every entry is keyed by fingerprints (short SHA-256 hashes of JSON payloads)
of everything that determines it, so a changed config, input or code never reads a stale entry.

A cache can only change speed (docs/architecture.md invariant 1):

* entries are written atomically (:func:`vprbench.store.atomic.atomic_write`), so a crash or two runs
  at once never leave a torn file;
* entries are validated when read (:func:`load_array`: readable, and the shape, dtype and
  finiteness the caller expects); a damaged entry is reported in one line naming the file,
  deleted and recomputed — never used, never fatal;
* a cache folder that cannot be written (read-only) is used for reading only, with one warning,
  and the run goes on uncached.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.store.atomic import atomic_write, folder_is_writable

_WRITABLE: dict[str, bool] = {}


def cache_root() -> Path:
    """The cache folder (``$VPRBENCH_CACHE`` or ``~/.cache/vprbench``)."""
    env = os.environ.get("VPRBENCH_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vprbench"


def anchor_cache_root() -> None:
    """Make a relative ``$VPRBENCH_CACHE`` absolute (from the working directory of now), so that
    code that changes the working directory later (a plugin's) does not move the cache."""
    env = os.environ.get("VPRBENCH_CACHE")
    if env and not Path(env).expanduser().is_absolute():
        os.environ["VPRBENCH_CACHE"] = os.path.abspath(os.path.expanduser(env))


def cache_writable() -> bool:
    """True if entries can be written under :func:`cache_root` (checked once per folder; a
    read-only cache gives one warning and the run continues without writing entries)."""
    root = str(cache_root())
    if root not in _WRITABLE:
        _WRITABLE[root] = folder_is_writable(cache_root())
        if not _WRITABLE[root]:
            from vprbench.progress import say

            say(f"warning: the cache folder {root} cannot be written; running without caching "
                "(set VPRBENCH_CACHE to a writable folder to keep frames, descriptors and checkpoints)")
    return _WRITABLE[root]


def fingerprint(payload: Any, length: int = 16) -> str:
    """Short stable hash of a JSON-serialisable payload."""
    blob = json.dumps(payload, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


def save_array(path: Path, array: np.ndarray) -> bool:
    """Write ``array`` to ``path`` (.npy) atomically; returns False where the cache is read-only.

    Raises:
        OutputError: the disk is full (or another write error in a writable cache).
    """
    if not cache_writable():
        return False
    with atomic_write(path) as fh:
        np.save(fh, array)
    return True


def damaged(path: Path, why: str) -> None:
    """Report a damaged cache entry in one line and delete it (it will be recomputed)."""
    from vprbench.progress import say

    say(f"cache entry {path} is damaged ({why}); deleting it and recomputing")
    try:
        Path(path).unlink()
    except OSError:
        pass


def load_array(path: Path, *, rows: int | None = None, shape: tuple | None = None, dtype: Any = None,
               finite: bool = False) -> np.ndarray | None:
    """Read an .npy written by :func:`save_array`, validated; ``None`` if absent or damaged.

    Args:
        rows: expected length of the first axis; ``shape``: expected full shape (``None`` entries
            match anything); ``dtype``: expected dtype; ``finite``: every value must be finite.

    A file that cannot be read or fails a check is reported and deleted (see :func:`damaged`).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - EOFError, ValueError, OSError, zipfile errors…
        damaged(path, f"unreadable: {type(exc).__name__}: {exc}")
        return None
    why = None
    if rows is not None and (arr.ndim == 0 or arr.shape[0] != rows):
        why = f"{arr.shape[0] if arr.ndim else 0} rows, expected {rows}"
    elif shape is not None and (arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape))):
        why = f"shape {arr.shape}, expected {tuple('*' if s is None else s for s in shape)}"
    elif dtype is not None and arr.dtype != np.dtype(dtype):
        why = f"dtype {arr.dtype}, expected {np.dtype(dtype)}"
    elif finite and not np.isfinite(arr).all():
        why = f"{int((~np.isfinite(arr)).sum())} NaN/inf values"
    if why:
        damaged(path, why)
        return None
    return arr

