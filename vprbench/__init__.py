"""vprbench: a benchmark suite for visual place recognition descriptors under changing conditions.

Public API: :func:`score` (descriptors or a difference matrix and ground truth in, PR curves and
metrics out, as an :class:`Evaluation`), :class:`GroundTruth`, :class:`SeqSLAMConfig`,
:func:`get_dataset` and :func:`list_datasets`, the :class:`Method` plugin interface,
:class:`TrainSet`, the method registry (:func:`create_method`, :func:`list_methods`, ...) and the
user-facing error types. See README.md ("Using vprbench from Python") and the command line.

``import vprbench`` stays cheap (NumPy only): the names below that need more are imported on
first use (module ``__getattr__``), and nothing imports torch or OpenCV until a method or dataset does.
"""
import importlib

from .errors import ConfigError, DatasetError, MethodError, MethodUnavailable, VprbenchError
from .method import Method, NoConfig, TrainSet
from .registry import create_method, list_methods, load_plugin, register_method

__version__ = "0.1.0"

#: name → module that defines it, imported on first access.
_LAZY = {
    "score": "api", "Evaluation": "api", "GroundTruth": "ground_truth", "SeqSLAMConfig": "matching",
    "PRCurve": "metrics", "get_dataset": "dataset_registry", "list_datasets": "dataset_registry",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'vprbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "ConfigError",
    "DatasetError",
    "Evaluation",
    "GroundTruth",
    "Method",
    "MethodError",
    "MethodUnavailable",
    "NoConfig",
    "PRCurve",
    "SeqSLAMConfig",
    "TrainSet",
    "VprbenchError",
    "create_method",
    "get_dataset",
    "list_datasets",
    "list_methods",
    "load_plugin",
    "register_method",
    "score",
    "__version__",
]
