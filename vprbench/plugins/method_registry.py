"""Method registry: built-ins, the ``vprbench.methods`` entry-point group and ``--plugin`` files.

Like torchvision's and timm's model registries: :func:`register_method` adds a class under a
name, :func:`list_methods` and :func:`create_method` read it. Loading errors of plugins are
collected per plugin (see :func:`plugin_errors`) so that one broken plugin never hides the others.
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Callable, TypeVar

from vprbench.errors import MethodError, VprbenchError
from vprbench.plugins.containment import kept_process_state, stop_exception
from vprbench.plugins.method import Method
from vprbench.plugins.method_listing import BUILTIN_PACKAGE, Builtin, scan_builtins  # noqa: F401 (re-exported)

M = TypeVar("M", bound=type[Method])

_REGISTRY: dict[str, type[Method]] = {}
_SOURCES: dict[str, str] = {}
_PLUGIN_ERRORS: dict[str, str] = {}
_BUILTINS_LOADED = False
_ENTRY_POINTS_LOADED = False

#: name → what ``vprbench list`` shows of it, read from the modules' sources.
BUILTINS: dict[str, Builtin] = scan_builtins()
#: Built-in method modules, imported lazily on first registry access.
BUILTIN_MODULES = tuple(dict.fromkeys(b.module for b in BUILTINS.values()))


def torch_hub_dir() -> Path:
    """``torch.hub.get_dir()`` computed without importing torch (``$TORCH_HOME/hub``, else
    ``$XDG_CACHE_HOME/torch/hub``, else ``~/.cache/torch/hub``), as torch computes it."""
    import os

    home = os.environ.get("TORCH_HOME") or os.path.join(os.environ.get("XDG_CACHE_HOME", "~/.cache"), "torch")
    return Path(os.path.expanduser(home)) / "hub"


def listing() -> list[tuple[str, str, str, str, str]]:
    """``(name, kind, source, doc, status)`` of every method, without importing any of them.

    Built-ins come from :data:`BUILTINS` (status: their default weight file is there or not);
    entry-point plugins from their metadata (status ``not checked``: ``vprbench list --check``
    imports them). Methods registered in this process (``--plugin``) are shown as loaded.
    """
    rows = []
    for name, b in BUILTINS.items():
        status = "ok"
        missing = [torch_hub_dir() / w for w in b.weight_files if not (torch_hub_dir() / w).is_file()]
        if missing:
            status = (f"unavailable (weights {missing[0]} not found; pass --set "
                      f"{name}.weights_file=PATH, or see `vprbench list --check`)")
        rows.append((name, "learned" if b.learned else "fixed", "built-in", b.doc.replace("``", ""), status))
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in BUILTINS:
            continue
        dist = getattr(ep.dist, "name", "?") if ep.dist is not None else "?"
        rows.append((ep.name, "?", f"entry point ({dist})", ep.value, "not checked (vprbench list --check imports it)"))
    for name, cls in _REGISTRY.items():
        if name not in BUILTINS and all(r[0] != name for r in rows):
            doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
            rows.append((name, "learned" if cls.learned else "fixed", _SOURCES.get(name, "?"), doc, "loaded"))
    return sorted(rows)


ENTRY_POINT_GROUP = "vprbench.methods"


#: The plugin being imported (``plugin FILE.py``, ``entry point (dist)``): the source that
#: :func:`register_method` records while it runs, so a clash can name both sides.
_LOADING: list[str] = []


def register_method(name: str, *, source: str | None = None) -> Callable[[M], M]:
    """Class decorator registering a :class:`Method` subclass under ``name``.

    Raises:
        MethodError: ``name`` is not a usable name (empty, a path, brackets), it is a built-in's
            name, or another class from another source holds it (both sources named): a plugin
            never replaces a built-in or another plugin silently. Registering the same class, or
            the same module's class again (a plugin file loaded again after an edit), is allowed.
    """

    def decorate(cls: M) -> M:
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            raise TypeError(f"@register_method({name!r}) must decorate a vprbench.Method subclass")
        where = source or (_LOADING[-1] if _LOADING else _guess_source(cls))
        _check_claim(name, cls, where)
        cls.name = name
        _REGISTRY[name] = cls
        _SOURCES[name] = where
        return cls

    return decorate


def _same_definition(a: type, b: type) -> bool:
    """One class definition: the same class, or one of the same name from the same module or the
    same source file (a plugin file loaded again after an edit, or both imported and given as
    ``--plugin FILE.py``)."""
    if a is b:
        return True
    if a.__qualname__ != b.__qualname__:
        return False
    if a.__module__ == b.__module__:
        return True
    try:
        return Path(inspect.getsourcefile(a) or "").resolve() == Path(inspect.getsourcefile(b) or "-").resolve()
    except (TypeError, OSError):
        return False


def _check_claim(name: str, cls: type, where: str) -> None:
    """Refuse a name that is unusable, a built-in's, or held by another class (see :func:`register_method`)."""
    if not isinstance(name, str) or not name.strip() or any(ch in name for ch in "/\\[],") or name.startswith("."):
        raise MethodError(f"{where}: method name {name!r} cannot be used; a method name is a word such as "
                          "'my-method' (no '/', '\\', brackets or commas, not starting with '.')")
    builtin = BUILTINS.get(name)
    if builtin is not None and not (cls.__module__ == builtin.module or cls.__module__.startswith(builtin.module + ".")):
        raise MethodError(f"method {name!r} is a built-in ({builtin.module}); {where} registers {cls.__module__}."
                          f"{cls.__qualname__} under the same name. Register yours under another name, e.g. "
                          f"@register_method(\"my-{name}\")")
    held = _REGISTRY.get(name)
    if held is not None and not _same_definition(held, cls):
        raise MethodError(f"method {name!r} is registered twice: by {_SOURCES.get(name, _guess_source(held))} "
                          f"({held.__module__}.{held.__qualname__}) and by {where} ({cls.__module__}.{cls.__qualname__}); "
                          "rename one, or leave one plugin out")


def _guess_source(cls: type) -> str:
    return "built-in" if cls.__module__.startswith("vprbench.") else f"module {cls.__module__}"


def _load_builtins() -> None:
    global _BUILTINS_LOADED
    if _BUILTINS_LOADED:
        return
    _BUILTINS_LOADED = True
    for module in BUILTIN_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:  # a built-in whose dependency is missing: report, don't hide
                _PLUGIN_ERRORS[module] = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # noqa: BLE001 - reported by name, never hides the others
            _PLUGIN_ERRORS[module] = f"{type(exc).__name__}: {exc}"


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep.dist, "name", "?") if ep.dist is not None else "?"
        _LOADING.append(f"entry point ({dist})")
        try:
            with kept_process_state(f"entry point {ep.name!r} (import)"):
                obj = ep.load()
        except BaseException as exc:  # noqa: BLE001 - sys.exit() or a KeyboardInterrupt of its own included
            if stop_exception(exc):
                raise
            _PLUGIN_ERRORS[f"entry point {ep.name!r} ({ep.value})"] = f"{type(exc).__name__}: {exc}"
            continue
        finally:
            _LOADING.pop()
        if not (isinstance(obj, type) and issubclass(obj, Method)):
            _PLUGIN_ERRORS[f"entry point {ep.name!r} ({ep.value})"] = "does not point to a vprbench.Method subclass"
            continue
        try:
            _check_claim(ep.name, obj, f"entry point {ep.name!r} ({dist})")
        except MethodError as exc:  # the name keeps its first owner; the clash is shown by `vprbench list`
            _PLUGIN_ERRORS[f"entry point {ep.name!r} ({ep.value})"] = f"not loaded: {exc}"
            continue
        if obj.name != ep.name or _REGISTRY.get(ep.name) is not obj:
            obj.name = ep.name
            _REGISTRY[ep.name] = obj
        _SOURCES[ep.name] = f"entry point ({dist})"


def ensure_loaded() -> None:
    """Import built-in methods and entry-point plugins of every group (idempotent)."""
    from vprbench.plugins.extensions import load_all

    _load_builtins()
    _load_entry_points()
    load_all()


def _extension_state() -> tuple[set, set, set]:
    """Metric columns, matcher names and layouts registered now (what a plugin file may add)."""
    from vprbench.plugins.extensions import registered

    return registered("metric"), registered("matcher"), registered("layout")


def load_plugin(spec: str) -> list[str]:
    """Load methods from ``path/to/file.py``, ``module`` or ``module:Class``.

    A file or module registers its classes with ``@register_method``; ``module:Class`` registers
    ``Class`` (under its ``name`` attribute, or the class name in lower case).

    Returns:
        Names of the methods the plugin added.

    Raises:
        MethodError: the plugin cannot be found or imported (names the plugin and the error).
    """
    ensure_loaded()
    before = dict(_REGISTRY)
    extensions_before = _extension_state()
    target, _, attr = spec.partition(":") if not _looks_like_windows_path(spec) else (spec, "", "")
    try:
        if target.endswith(".py") or Path(target).is_file():
            path = Path(target)
            if not path.is_file():
                raise MethodError(f"plugin {spec!r}: no such file {path}; give a .py file or an importable module[:Class]")
            mod_name = f"vprbench_plugin_{path.stem}"
            spec_obj = importlib.util.spec_from_file_location(mod_name, path)
            if spec_obj is None or spec_obj.loader is None:
                raise MethodError(f"plugin {spec!r}: cannot import {path} as a Python module")
            module = importlib.util.module_from_spec(spec_obj)
            sys.modules[mod_name] = module
            _LOADING.append(f"plugin {spec}")
            try:
                with kept_process_state(f"plugin {spec!r} (import)"):
                    spec_obj.loader.exec_module(module)
            finally:
                _LOADING.pop()
        else:
            _LOADING.append(f"plugin {spec}")
            try:
                with kept_process_state(f"plugin {spec!r} (import)"):
                    module = importlib.import_module(target)
            finally:
                _LOADING.pop()
        if attr:
            cls = getattr(module, attr, None)
            if not (isinstance(cls, type) and issubclass(cls, Method)):
                raise MethodError(f"plugin {spec!r}: {attr!r} is not a vprbench.Method subclass in {target}")
            if cls not in _REGISTRY.values():
                register_method(cls.name or cls.__name__.lower(), source=f"plugin {spec}")(cls)
    except MethodError:
        raise
    except VprbenchError as exc:  # a refused registration (a metric column taken, a bad matcher name): its line
        raise MethodError(f"plugin {spec!r}: {exc}") from None
    except BaseException as exc:  # noqa: BLE001 - one line naming the plugin and its error
        if stop_exception(exc):  # a real Ctrl-C while importing
            raise
        raise MethodError(
            f"plugin {spec!r} failed to import: {type(exc).__name__}: {exc} "
            "(fix the plugin or leave it out of --plugin)"
        ) from None
    # New names, and names the plugin registered again (loading it a second time, e.g. after an edit).
    added = sorted(n for n, cls in _REGISTRY.items() if before.get(n) is not cls)
    for name in added:
        _SOURCES[name] = f"plugin {spec}"
    extended = any(after - was for was, after in zip(extensions_before, _extension_state()))
    if not added and not attr and not extended:
        raise MethodError(f"plugin {spec!r} registered nothing; decorate a Method subclass with "
                          "@register_method(\"name\"), a metric with @register_metric, a matcher with "
                          "@register_matcher, or call register_layout (docs/extending.md)")
    return added


def _looks_like_windows_path(spec: str) -> bool:
    return len(spec) > 2 and spec[1] == ":" and spec[2] in "\\/"


def list_methods() -> list[str]:
    """Names of all registered methods, sorted."""
    ensure_loaded()
    return sorted(_REGISTRY)


def method_class(name: str) -> type[Method]:
    """The class registered under ``name``.

    Raises:
        MethodError: unknown name; the message lists the known ones.
    """
    ensure_loaded()
    try:
        return _REGISTRY[name]
    except KeyError:
        hint = f"; plugins that failed to load: {', '.join(_PLUGIN_ERRORS)}" if _PLUGIN_ERRORS else ""
        raise MethodError(
            f"unknown method {name!r}; known methods: {', '.join(sorted(_REGISTRY))} "
            f"(see `vprbench list`, or load your own with --plugin FILE.py){hint}"
        ) from None


def create_method(name: str, config: Any = None, **kwargs: Any) -> Method:
    """Instantiate the method registered under ``name`` (``config``: dataclass, dict or None)."""
    return method_class(name)(config, **kwargs)


def method_source(name: str) -> str:
    ensure_loaded()
    return _SOURCES.get(name, "?")


def plugin_errors() -> dict[str, str]:
    """Plugins (modules, entry points of every group) that failed to load, with their errors."""
    from vprbench.plugins.extensions import group_errors

    ensure_loaded()
    return {**_PLUGIN_ERRORS, **group_errors()}


def snapshot() -> dict[str, Any]:
    """Copy of the registry's state, for :func:`restore` (tests, notebooks trying plugins)."""
    from vprbench.plugins import dataset_registry
    from vprbench.scoring import registry as scoring_registry

    ensure_loaded()
    return {"registry": dict(_REGISTRY), "sources": dict(_SOURCES), "errors": dict(_PLUGIN_ERRORS),
            "entry_points_loaded": _ENTRY_POINTS_LOADED, "scoring": scoring_registry.snapshot(),
            "layouts": dict(dataset_registry.registered_layouts())}


def restore(state: dict[str, Any]) -> None:
    """Put back a :func:`snapshot`: methods, metrics, matchers and layouts registered since then
    are forgotten."""
    global _ENTRY_POINTS_LOADED
    from vprbench.plugins import dataset_registry
    from vprbench.scoring import registry as scoring_registry

    for target, key in ((_REGISTRY, "registry"), (_SOURCES, "sources"), (_PLUGIN_ERRORS, "errors"),
                        (dataset_registry._LAYOUTS, "layouts")):
        target.clear()
        target.update(state[key])
    scoring_registry.restore(state["scoring"])
    _ENTRY_POINTS_LOADED = state["entry_points_loaded"]


def rescan_entry_points() -> None:
    """Read the ``vprbench.methods`` entry-point group again (e.g. after installing a plugin)."""
    global _ENTRY_POINTS_LOADED
    _ENTRY_POINTS_LOADED = False
    _load_entry_points()
