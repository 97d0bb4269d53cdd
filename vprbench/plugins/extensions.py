"""Entry-point groups of the extensions other than methods: ``vprbench.metrics``,
``vprbench.matchers`` and ``vprbench.layouts`` (``vprbench.methods``: :mod:`vprbench.plugins.method_registry`).

An entry point names the decorated object (``my_column = "mypkg.scoring:my_metric"``); loading it
imports its module, whose ``@vprbench.register_metric`` / ``register_matcher`` /
``register_layout`` runs. Each group is read once per process; an entry point that fails to
import, or registers nothing under its name, is recorded by name (:func:`group_errors`, shown by
``vprbench list``) and never hides the others.
"""
from __future__ import annotations

from importlib.metadata import entry_points

from vprbench.plugins.containment import kept_process_state, stop_exception

#: Group → what its entry points register.
GROUPS = {"vprbench.metrics": "metric", "vprbench.matchers": "matcher", "vprbench.layouts": "layout"}
_LOADED: set[str] = set()
_ERRORS: dict[str, str] = {}


def registered(kind: str) -> set[str]:
    """Names (metric columns, matcher names, layout names) registered now of one kind."""
    if kind == "layout":
        from vprbench.plugins.dataset_registry import _LAYOUTS, _load_builtin_layouts

        _load_builtin_layouts()  # the built-ins first, so that only what a plugin adds is new
        return set(_LAYOUTS)
    from vprbench.scoring import registry

    registry.metric_specs()  # the built-ins first
    return set(registry._METRICS if kind == "metric" else registry._MATCHERS)


def load_group(group: str) -> None:
    """Load every entry point of ``group`` (one of :data:`GROUPS`), once."""
    if group in _LOADED:
        return
    _LOADED.add(group)
    kind = GROUPS[group]
    for ep in entry_points(group=group):
        key = f"{group} entry point {ep.name!r} ({ep.value})"
        try:
            with kept_process_state(f"entry point {ep.name!r} (import)"):
                ep.load()
        except BaseException as exc:  # noqa: BLE001 - recorded by name, never hides the others
            if stop_exception(exc):
                raise
            _ERRORS[key] = f"{type(exc).__name__}: {exc}"
            continue
        if ep.name not in registered(kind):
            _ERRORS[key] = (f"registered no {kind} named {ep.name!r}; decorate it with "
                            f"@vprbench.register_{kind}({ep.name!r}, ...) or name the entry point as it registers")


def load_all() -> None:
    """Every group of :data:`GROUPS` (what a run scores with, what a folder may be)."""
    for group in GROUPS:
        load_group(group)


def group_errors() -> dict[str, str]:
    """Entry points of these groups that failed to load, with their errors."""
    return dict(_ERRORS)


def rescan() -> None:
    """Read the groups again (e.g. after installing a plugin)."""
    _LOADED.clear()
    load_all()
