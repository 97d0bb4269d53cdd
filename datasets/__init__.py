"""Dataset loaders and presets (imported as ``vprbench.datasets``).

``get_dataset(name_or_path, **params)`` returns a :class:`Dataset`; ``list_datasets()`` the names.
The registry itself is core (:mod:`vprbench.plugins.dataset_registry`): it names the named kinds'
modules as strings; each folder layout's module registers itself with ``@register_layout`` on its
opener, and the registry imports those modules when a folder is first recognised — nothing here is
imported until needed (``import vprbench.datasets.configs`` stays free of OpenCV).
"""
from __future__ import annotations

from typing import Any

from vprbench.plugins.dataset_registry import get_dataset, list_datasets, register_dataset
from vprbench.scoring.ground_truth import GroundTruth

_LAZY = {"Dataset": ".base", "SplitSpec": ".base", "read_image": ".image_files", "resize_frame": ".image_files"}

__all__ = ["Dataset", "GroundTruth", "SplitSpec", "get_dataset", "list_datasets", "read_image", "register_dataset",
           "resize_frame"]


def __getattr__(name: str) -> Any:  # PEP 562: the OpenCV-backed base module loads on first use
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
