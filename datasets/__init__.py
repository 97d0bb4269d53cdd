"""Dataset loaders and presets (imported as ``vprbench.datasets``).

``get_dataset(name_or_path, **params)`` returns a :class:`Dataset`; ``list_datasets()`` the names.
"""
from .base import Dataset, SplitSpec, pair_label, read_image, resize_frame
from .ground_truth import GroundTruth
from .registry import get_dataset, list_datasets, register_dataset

__all__ = ["Dataset", "GroundTruth", "SplitSpec", "get_dataset", "list_datasets", "pair_label",
           "read_image", "register_dataset", "resize_frame"]
