"""The dataset registry: dataset kinds by name, or a folder path, with typed parameters.

Built-in named kinds are listed here as strings (module paths), so the core never imports
``vprbench.datasets`` until a dataset is opened. A folder layout declares itself in its own module
with :func:`register_layout` (its recogniser, its opener, its parameters), the built-ins
(``vprbench.datasets.vpr_bench`` …) exactly as a third party's (``--plugin FILE.py`` or the
``vprbench.layouts`` entry-point group); the built-in layout modules are imported when a folder is
first recognised, and ``vprbench list`` reads their declarations without importing them
(:func:`declared_builtin_layouts`: OpenCV stays unloaded). A third-party kind chosen by name
registers with :func:`register_dataset`. Every kind declares a config dataclass (:mod:`vprbench.datasets.configs`)
whose typed fields are the parameters it takes; :func:`get_dataset` checks the parameters against
it (unknown key, wrong type, out of range: one line) and then calls the kind's factory as
``factory(source, config)`` with ``source`` the registered name or the folder path.
"""
from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from vprbench.errors import ConfigError, DatasetError
from vprbench.params import build


@dataclass(frozen=True)
class DatasetKind:
    """One kind of dataset: how to open it, which parameters it takes, what it is."""

    name: str
    factory: str | Callable[..., Any]  # "module:function" or the callable
    config: str | type  # "module:Class" or the dataclass
    doc: str
    layout: str = ""

    def resolve(self, attr: str) -> Any:
        target = getattr(self, attr)
        if not isinstance(target, str):
            return target
        module, _, name = target.partition(":")
        return getattr(importlib.import_module(module), name)


_D = "vprbench.datasets"
#: Kinds chosen by name (``--datasets nordland``).
NAMED: dict[str, DatasetKind] = {
    "synthetic-seasons": DatasetKind(
        "synthetic-seasons", f"{_D}.synthetic.dataset:synthetic_seasons", f"{_D}.configs:SyntheticConfig",
        "procedural road route under spring/summer/fall/winter (built-in default)", "no files (rendered)"),
    "synthetic-weather": DatasetKind(
        "synthetic-weather", f"{_D}.synthetic.dataset:synthetic_weather", f"{_D}.configs:SyntheticConfig",
        "procedural road route under overcast/rain/fog with strong viewpoint change (GTAV-like)",
        "no files (rendered)"),
    "nordland": DatasetKind(
        "nordland", f"{_D}.paper_presets:nordland", f"{_D}.configs:NordlandConfig",
        "Nordland four seasons, MDFL protocol (user-supplied; --data-root)", "spring/ summer/ fall/ winter/"),
    "gtav": DatasetKind(
        "gtav", f"{_D}.paper_presets:gtav", f"{_D}.configs:GTAVConfig",
        "GTAV sunny/rainy/foggy, MDFL protocol (user-supplied; --data-root)", "sunny/ rainy/ foggy/"),
}
#: Modules that declare more named kinds (``"module:function"`` returning ``{name: DatasetKind}``),
#: merged in on first use, after which :data:`NAMED` (built-ins, :func:`register_dataset`) wins: the
#: download catalogue's datasets (``vprbench datasets list``).
PROVIDERS = [f"{_D}.downloads.catalogue:dataset_kinds"]
_provided: dict[str, DatasetKind] | None = None


def named_kinds() -> dict[str, DatasetKind]:
    """Every dataset kind chosen by name: the providers' and :data:`NAMED`."""
    global _provided
    if _provided is None:
        _provided = {}
        for target in PROVIDERS:
            module, _, fn = target.partition(":")
            _provided.update(getattr(importlib.import_module(module), fn)())
    return {**_provided, **NAMED}


@dataclass(frozen=True)
class Layout:
    """A folder layout (``--datasets PATH``): how it is recognised, and the kind it opens as.

    ``recognise(path) -> bool`` (or ``"module:function"``) says whether a folder is in this layout;
    layouts are tried in ascending ``priority`` (ties: by name), the first that recognises a
    folder opens it, and a folder none recognises opens as ``folder``.
    """

    kind: DatasetKind
    recognise: str | Callable[[Path], bool]
    priority: int

    def recognises(self, path: Path) -> bool:
        test = self.recognise
        if isinstance(test, str):
            module, _, fn = test.partition(":")
            test = getattr(importlib.import_module(module), fn)
        return bool(test(path))


_LAYOUTS: dict[str, Layout] = {}
#: The layout a folder that no other layout recognises opens as (one sub-folder per condition).
FALLBACK_LAYOUT = "folder"
#: ``priority`` a layout gets unless it says: after the built-in specific layouts (100–300),
#: before the fallback ``folder`` (1000).
DEFAULT_PRIORITY = 500
#: The package whose modules hold the built-in layouts, each registering itself with
#: :func:`register_layout` (imported on first use: :func:`_load_builtin_layouts`).
BUILTIN_PACKAGE = "vprbench.datasets"
_builtins_loaded = False


def register_layout(name: str, *, recognise: str | Callable[[Path], bool], open: str | Callable[..., Any] | None = None,
                    config: str | type, doc: str = "", layout: str = "", priority: int = DEFAULT_PRIORITY) -> Any:
    """Register a folder layout: folders ``recognise(path)`` accepts open as
    ``open(path, config) -> Dataset``, ``config`` the layout's parameter dataclass (its typed fields
    are the ``dataset.*`` keys it takes, checked by :func:`get_dataset`). ``doc``: one line for
    ``vprbench datasets``/``list``; ``layout``: what the folder holds, e.g. ``"images/ gt.csv"``.
    Callables may be given as ``"module:function"`` (imported when first used). Without ``open``,
    a decorator of the opener (which it returns unchanged), as the built-in layouts use it;
    with ``open``, the layout's :class:`DatasetKind`.

    Raises:
        DatasetError: the name is not a word, or another definition holds it (a built-in's included);
            ``priority`` is not an integer; ``config`` is not a dataclass.
    """
    if open is None:
        def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
            register_layout(name, recognise=recognise, open=fn, config=config, doc=doc, layout=layout, priority=priority)
            return fn

        return decorate
    where = getattr(open, "__module__", None) or str(open).partition(":")[0]
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\[],: ") or name.startswith("."):
        raise DatasetError(f"{where}: layout name {name!r} cannot be used; give a word such as 'my-layout'")
    if not isinstance(priority, int) or isinstance(priority, bool):
        raise DatasetError(f"layout {name!r}: priority must be an integer (lower is tried first), not {priority!r}")
    if not isinstance(config, str) and not (isinstance(config, type) and dataclasses.is_dataclass(config)):
        raise DatasetError(f"layout {name!r}: config must be a dataclass (its fields are the layout's parameters)")
    for what, fn in (("recognise", recognise), ("open", open)):
        if not (callable(fn) or (isinstance(fn, str) and ":" in fn)):
            raise DatasetError(f"layout {name!r}: {what} must be a function or 'module:function', not {fn!r}")
    kind = DatasetKind(name, open, config, doc or (getattr(open, "__doc__", None) or "").strip().split("\n")[0], layout)
    if not where.startswith(f"{BUILTIN_PACKAGE}."):
        _load_builtin_layouts()  # a plugin's layout is checked against the built-ins' names
    held = _LAYOUTS.get(name)
    if held is not None and _where(held.kind.factory) != _where(open):
        raise DatasetError(f"layout {name!r} is registered twice: by {_where(held.kind.factory)} and by {_where(open)}; "
                           "rename one, or leave one plugin out")
    _LAYOUTS[name] = Layout(kind, recognise, priority)
    return kind


def _where(fn: Any) -> str:
    return fn if isinstance(fn, str) else f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', fn)}"


def layouts() -> list[Layout]:
    """The registered layouts in the order they are tried (``priority``, then name)."""
    return sorted(registered_layouts().values(), key=lambda l: (l.priority, l.kind.name))


def registered_layouts() -> dict[str, Layout]:
    """Every layout registered now by name: the built-ins, the entry points', the plugins'."""
    _load_builtin_layouts()
    _load_layout_plugins()
    return _LAYOUTS


def _load_builtin_layouts() -> None:
    """Import each module of :data:`BUILTIN_PACKAGE` that declares a layout, once: it registers itself."""
    global _builtins_loaded
    if not _builtins_loaded:
        _builtins_loaded = True
        for module in sorted({d["module"] for d in declared_builtin_layouts()}):
            importlib.import_module(module)


def declared_builtin_layouts() -> list[dict[str, Any]]:
    """The built-in layouts as their modules declare them, read with :mod:`ast` (nothing imported):
    per ``@register_layout(name, …)`` of a module of :data:`BUILTIN_PACKAGE`, its literal ``name``,
    ``doc`` (else the opener's first docstring line), ``layout``, ``priority`` and the ``module``."""
    import ast
    import importlib.util

    out = []
    for folder in importlib.util.find_spec(BUILTIN_PACKAGE).submodule_search_locations or []:
        for path in sorted(Path(folder).glob("*.py")):
            text = path.read_text(encoding="utf-8")
            if "@register_layout(" not in text:
                continue
            for node in ast.parse(text, filename=str(path)).body:
                for deco in getattr(node, "decorator_list", []):
                    if isinstance(deco, ast.Call) and getattr(deco.func, "id", None) == "register_layout":
                        keys = {k.arg: k.value for k in deco.keywords}
                        doc = ast.get_docstring(node) or ""
                        out.append({"name": ast.literal_eval(deco.args[0]), "module": f"{BUILTIN_PACKAGE}.{path.stem}",
                                    "doc": ast.literal_eval(keys["doc"]) if "doc" in keys else doc.strip().split("\n")[0],
                                    "layout": ast.literal_eval(keys["layout"]) if "layout" in keys else "",
                                    "priority": ast.literal_eval(keys["priority"]) if "priority" in keys
                                    else DEFAULT_PRIORITY})
    return out


def _load_layout_plugins() -> None:
    """The ``vprbench.layouts`` entry-point group, once (:mod:`vprbench.plugins.extensions`)."""
    from vprbench.plugins.extensions import load_group

    load_group("vprbench.layouts")


def register_dataset(name: str, factory: Callable[..., Any], config: type, doc: str = "", layout: str = "") -> None:
    """Register a dataset kind: ``factory(name, config) -> Dataset`` with ``config`` a dataclass."""
    NAMED[name] = DatasetKind(name, factory, config, doc or (factory.__doc__ or "").strip().split("\n")[0], layout)


def list_datasets() -> dict[str, str]:
    """Registered dataset names and folder layouts → one-line descriptions."""
    out = {name: kind.doc + (f"; layout {kind.layout}" if kind.layout else "") for name, kind in sorted(named_kinds().items())}
    _load_layout_plugins()
    shown = {d["name"]: d for d in declared_builtin_layouts()}  # the built-ins, without importing them
    shown.update({n: {"name": n, "doc": lay.kind.doc, "layout": lay.kind.layout, "priority": lay.priority}
                  for n, lay in _LAYOUTS.items()})
    for d in sorted(shown.values(), key=lambda d: (d["priority"], d["name"])):
        out[f"<folder: {d['name']}>"] = f"{d['doc']}; layout {d['layout']}"
    return out


def _kind_of_folder(path: Path) -> DatasetKind:
    for lay in layouts():
        if lay.recognises(path):
            return lay.kind
    return registered_layouts()[FALLBACK_LAYOUT].kind


def dataset_kind(spec: str) -> DatasetKind:
    """The kind a spec (name or folder) opens as.

    Raises:
        DatasetError: the name is unknown and no such folder exists.
    """
    named = named_kinds()
    if spec in named:
        return named[spec]
    path = Path(spec).expanduser()
    if path.is_dir():
        return _kind_of_folder(path)
    looks_like_path = "/" in spec or spec.startswith(".")
    what = f"dataset folder {path.resolve()} does not exist" if looks_like_path else f"unknown dataset {spec!r}"
    raise DatasetError(
        f"{what}; give a dataset name ({', '.join(sorted(named))}) or a folder with one sub-folder of "
        "images per condition (or VPR-Bench query/, ref/, ground_truth_new.npy; images/test/database/ and "
        "images/test/queries/ of VPR-datasets-downloader; two image folders with GT.npz of VPR_Tutorial)"
    )


def dataset_config(spec: str, params: dict[str, Any] | None = None) -> Any:
    """The typed config of dataset ``spec`` from raw ``params`` (checked, nothing opened)."""
    kind = dataset_kind(spec)
    try:
        return build(kind.resolve("config"), params or {}, "dataset", label=f"dataset {Path(spec).name or spec}")
    except ConfigError as exc:  # a dataset's parameters are a dataset problem, for the user and for callers
        raise DatasetError(str(exc)) from None


def get_dataset(spec: str, **params: Any) -> Any:
    """A dataset by registered name, or by path to a folder (its layout picks the kind).

    Raises:
        DatasetError / ConfigError: unknown name, missing folder, or bad parameters.
    """
    kind = dataset_kind(spec)
    config = dataset_config(spec, params)
    if spec not in named_kinds():  # a folder: opened by its absolute path, so no later chdir moves it
        spec = _absolute(spec)
    root = getattr(config, "root", None)
    if isinstance(root, (str, Path)) and str(root) and dataclasses.is_dataclass(config):
        config = dataclasses.replace(config, root=type(root)(_absolute(str(root))))
    return kind.resolve("factory")(spec, config)


def _absolute(path: str) -> str:
    """``path`` from the working directory of now, not normalised (``route/a/..`` keeps its name ``..``)."""
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else Path.cwd() / p)


def download_command():
    """The ``vprbench datasets`` command (list, download) of the built-in catalogue, found by name
    like every built-in dataset kind: ``vprbench.datasets.downloads.command``."""
    return importlib.import_module("vprbench.datasets.downloads.command")
