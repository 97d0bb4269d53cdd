"""Dataset registry: presets by name (``nordland``, ``synthetic-seasons``…) or a folder path."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from vprbench.errors import DatasetError

from .base import Dataset

DatasetFactory = Callable[..., Dataset]
_FACTORIES: dict[str, DatasetFactory] = {}
_DOCS: dict[str, str] = {}


def register_dataset(name: str, doc: str = "") -> Callable[[DatasetFactory], DatasetFactory]:
    """Register ``factory(**params) -> Dataset`` under ``name``."""

    def decorate(factory: DatasetFactory) -> DatasetFactory:
        _FACTORIES[name] = factory
        _DOCS[name] = doc or (factory.__doc__ or "").strip().splitlines()[0] if (doc or factory.__doc__) else ""
        return factory

    return decorate


def list_datasets() -> dict[str, str]:
    """Registered dataset names → one-line descriptions."""
    _load()
    return dict(sorted(_DOCS.items()))


def get_dataset(spec: str, **params: Any) -> Dataset:
    """A dataset by registered name, or by path to a folder.

    A folder holding ``query/``, ``ref/`` and ``ground_truth_new.npy`` is read in VPR-Bench
    format; any other folder as one sub-folder of images per condition.

    Raises:
        DatasetError: the name is unknown and no such folder exists.
    """
    _load()
    if spec in _FACTORIES:
        return _FACTORIES[spec](**params)
    path = Path(spec).expanduser()
    if path.is_dir():
        from .vpr_bench import VprBenchDataset, looks_like_vpr_bench
        from .folder import FolderDataset

        if looks_like_vpr_bench(path):
            return VprBenchDataset(path, **params)
        return FolderDataset(path, **params)
    looks_like_path = "/" in spec or spec.startswith(".")
    what = f"dataset folder {path.resolve()} does not exist" if looks_like_path else f"unknown dataset {spec!r}"
    raise DatasetError(
        f"{what}; give a dataset name ({', '.join(sorted(_FACTORIES))}) or a folder with one sub-folder of "
        "images per condition (or VPR-Bench query/, ref/, ground_truth_new.npy)"
    )


def _load() -> None:
    # Import the modules that register presets (they call register_dataset at import).
    from . import folder, presets, vpr_bench  # noqa: F401

    try:
        from . import synthetic  # noqa: F401
    except ImportError as exc:  # pragma: no cover - only while the package is incomplete
        if "synthetic" not in str(exc):
            raise
