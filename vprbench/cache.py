"""Where caches live and how their keys are made.

Descriptor, frame and checkpoint caches sit under :func:`cache_root` (``$VPRBENCH_CACHE``, else
``~/.cache/vprbench``). Every entry is keyed by fingerprints (short SHA-256 hashes of JSON payloads)
of everything that determines it, so a changed config or dataset never reads a stale entry.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
from pathlib import Path
from typing import Any

import numpy as np


def cache_root() -> Path:
    """The cache folder (``$VPRBENCH_CACHE`` or ``~/.cache/vprbench``)."""
    env = os.environ.get("VPRBENCH_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vprbench"


def fingerprint(payload: Any, length: int = 16) -> str:
    """Short stable hash of a JSON-serialisable payload."""
    blob = json.dumps(payload, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


def save_array(path: Path, array: np.ndarray) -> None:
    """Write ``array`` to ``path`` (.npy) atomically, so an interrupted run never leaves a torn file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # A unique temporary name: two runs writing the same entry at once must not collide.
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    with open(tmp, "wb") as fh:
        np.save(fh, array)
    os.replace(tmp, path)


def load_array(path: Path) -> np.ndarray | None:
    """Read an .npy written by :func:`save_array`; ``None`` if absent or unreadable."""
    if not path.is_file():
        return None
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
