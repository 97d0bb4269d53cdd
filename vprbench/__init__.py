"""vprbench: a benchmark suite for visual place recognition descriptors under changing conditions.

Public API: the :class:`Method` plugin interface, :class:`TrainSet`, the method registry and the
user-facing error types. See README.md for the command line.
"""
from .errors import ConfigError, DatasetError, MethodError, MethodUnavailable, VprbenchError
from .method import Method, NoConfig, TrainSet
from .registry import create_method, list_methods, load_plugin, register_method

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "DatasetError",
    "Method",
    "MethodError",
    "MethodUnavailable",
    "NoConfig",
    "TrainSet",
    "VprbenchError",
    "create_method",
    "list_methods",
    "load_plugin",
    "register_method",
    "__version__",
]
