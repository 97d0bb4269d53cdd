"""vprbench: a benchmark suite for visual place recognition descriptors under changing conditions.

Public API: :func:`score` (descriptors or a difference matrix and ground truth in, PR curves and
metrics out, as an :class:`Evaluation`), :class:`GroundTruth`, :class:`SeqSLAMConfig`,
:func:`get_dataset` and :func:`list_datasets`, the :class:`Method` plugin interface,
:class:`TrainSet`, the method registry (:func:`create_method`, :func:`list_methods`, ...) and the
user-facing error types, and the extension decorators :func:`register_metric` (on ``fn(cell) ->
float``, a :class:`Cell`), :func:`register_matcher` (on ``fn(D, config) -> MatchResult``) and
:func:`register_layout` (docs/extending.md). See README.md ("Using vprbench from Python") and the command line.

``import vprbench`` stays cheap (NumPy only): the names below that need more are imported on
first use (module ``__getattr__``), and nothing imports torch or OpenCV until a method or dataset does.

The package is laid out in rooms by layer, each importing only the rooms below it (a test keeps
the direction; ``docs/architecture.md`` draws it):

* foundation — :mod:`vprbench.errors`, :mod:`vprbench.params` (typed parameters), :mod:`vprbench.progress`;
* :mod:`vprbench.scoring` — distances, matchers, ground truth, metrics: pure numerics;
* :mod:`vprbench.store` — caches, atomic writes, the run-folder format, its writer and reader;
* :mod:`vprbench.plugins` — the method and dataset contracts and their registries;
* :mod:`vprbench.engine` — configuration, pre-flight, tasks, executors, the runner;
* :mod:`vprbench.report` — tables, figures and HTML from run folders;
* on top: :mod:`vprbench.cli`, :mod:`vprbench.api` (:func:`score`), :mod:`vprbench.testing`.

The built-in methods (``vprbench.methods``) and datasets (``vprbench.datasets``) build on the
plugin room like any third-party plugin.
"""
import importlib

from vprbench.errors import ConfigError, DatasetError, MethodError, MethodUnavailable, VprbenchError
from vprbench.plugins.method import Method, NoConfig, TrainSet
from vprbench.plugins.method_registry import create_method, list_methods, load_plugin, register_method

from vprbench._version import __version__

#: name → module that defines it, imported on first access.
_LAZY = {
    "score": "api", "Evaluation": "api", "GroundTruth": "scoring.ground_truth", "SeqSLAMConfig": "scoring.matching",
    "PRCurve": "scoring.metrics", "get_dataset": "plugins.dataset_registry", "list_datasets": "plugins.dataset_registry",
    "register_metric": "scoring.registry", "register_matcher": "scoring.registry", "Cell": "scoring.registry",
    "MatchResult": "scoring.matching", "CellSettings": "scoring.settings", "register_layout": "plugins.dataset_registry",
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
    "Cell",
    "CellSettings",
    "ConfigError",
    "DatasetError",
    "Evaluation",
    "GroundTruth",
    "MatchResult",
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
    "register_layout",
    "register_matcher",
    "register_method",
    "register_metric",
    "score",
    "__version__",
]
