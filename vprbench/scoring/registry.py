"""The metric and matcher registries: each metric and matcher declares itself where it is defined.

A **matcher** turns a difference matrix into one match per query::

    @register_matcher("nn-distance", title="nearest neighbour, distance confidence")
    def nn_distance(D, config):            # D: (n_ref, n_query) float32, lower = more similar
        best = D.argmin(axis=0)
        return MatchResult(best, -D[best, np.arange(D.shape[1])].astype(np.float64))

``config`` is the cell's :class:`~vprbench.scoring.settings.CellSettings` (``config.matcher``: the
run's SeqSLAM parameters, ``matcher.*`` keys; ``config.single_confidence``). Every matcher gets a
row per cell in ``metrics.csv``, a PR curve under ``pr/`` and its rows in ``predictions/``.

A **metric** is one ``metrics.csv`` column, a number per matcher row::

    @register_metric("r_at_10p", label="R@10%P", matchers=("single",))
    def recall_at_ten_percent(cell):       # cell: a Cell (below)
        ...

``matchers``: the matchers whose rows get a value (``None``: every matcher's; the others get NaN).
The built-ins (``seqslam``, ``single`` in :mod:`vprbench.scoring.matching`; ``auc`` … ``extended_precision``
in :mod:`vprbench.scoring.metrics`) are registered the same way, first, so the built-in columns and
rows keep their order; a plugin's come after them in registration order. Names are checked here,
once: a matcher name is a file-name word (it names ``pr/`` files), a metric column a lower-case
identifier that no ``metrics.csv`` column already has; re-registering a name from another
function is refused in one line naming both.
"""
from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, TypeVar

from vprbench.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

    from vprbench.scoring.ground_truth import GroundTruth
    from vprbench.scoring.matching import MatchResult
    from vprbench.scoring.metrics import PRCurve
    from vprbench.scoring.settings import CellSettings

F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True)
class MetricSpec:
    """One value column of ``metrics.csv``: its label in tables and which matchers define it.

    ``fn(cell) -> float`` computes it (``None`` for a column read back from a run folder);
    ``builtin``: one of vprbench's own, whose values are fractions in [0, 1] (a plugin metric's
    values are only checked to be numbers, ``docs/extending.md``).
    """

    column: str
    label: str
    matchers: tuple[str, ...] | None = None  # None: every matcher
    fn: Callable[["Cell"], float] | None = None
    builtin: bool = False

    def record(self) -> dict[str, Any]:
        """What ``run.json`` keeps of it (``scoring.metrics``)."""
        return {"column": self.column, "label": self.label,
                "matchers": None if self.matchers is None else list(self.matchers)}


@dataclass(frozen=True)
class MatcherSpec:
    """One matcher: its ``matcher`` value in ``metrics.csv`` and its title in tables and figures.

    ``fn(D, config) -> MatchResult`` runs it on ``D[ref, query]`` (``None`` when read back).
    """

    name: str
    title: str
    fn: Callable[..., "MatchResult"] | None = None
    builtin: bool = False
    #: Used when ``--matchers`` is not given (the built-in ``seqslam`` and ``single``, every plugin's);
    #: ``False``: only when named (``delta``, ``smooth``).
    default: bool = True
    #: A dataclass of the matcher's own parameters (``--set NAME.KEY=…``), or None.
    config: type | None = None
    #: Sequence descriptors: ``transform(X, config) -> X'`` per condition's ``(N, D)`` sequence; the
    #: matcher then gets ``D`` of the transformed descriptors under ``distance`` instead of the method's.
    transform: Callable[..., Any] | None = None
    distance: str | None = None
    #: Follows the frames' route order (SeqSLAM, Delta Descriptors): refused on unordered datasets.
    sequence: bool = False
    #: A learned sequence descriptor: ``fit(X, conditions, places, config, seed) -> f`` on the unit's
    #: *training* descriptors (``(N, D)``, ``(N,)``, ``(N,)``; the engine computes them only for a run
    #: that names such a matcher), once per unit; ``f(X)`` maps each condition's ``(N, D)`` test
    #: descriptors to ``(N, D')``, compared under ``distance``; ``fn(D', settings, D)`` then gets the
    #: learned distances and the method's own (a re-ranking may use both).
    fit: Callable[..., Any] | None = None

    def record(self) -> dict[str, Any]:
        """What ``run.json`` keeps of it (``scoring.matchers``)."""
        return {"name": self.name, "title": self.title}


@dataclass(frozen=True)
class Cell:
    """What a metric function sees of one matcher on one (reference, query) cell.

    Attributes:
        matcher: the matcher's name (``"seqslam"``, ``"single"``, a plugin's).
        result: its :class:`~vprbench.scoring.matching.MatchResult` (``best_ref`` ``(Q,)`` int64,
            -1 unscored; ``confidence`` ``(Q,)`` float64, higher = surer, NaN unscored).
        gt: the :class:`~vprbench.scoring.ground_truth.GroundTruth` the cell is scored against
            (``metrics.soft_ground_truth`` already applied).
        curve: its :class:`~vprbench.scoring.metrics.PRCurve`.
        ranked: ``(Q, K)`` int64, the single-image top-K references per query (K = the largest
            recall@N, at least 5), nearest first.
        settings: the cell's :class:`~vprbench.scoring.settings.CellSettings` (``recall_over`` …).
    """

    matcher: str
    result: "MatchResult"
    gt: "GroundTruth"
    curve: "PRCurve"
    ranked: "np.ndarray"
    settings: "CellSettings"


_METRICS: dict[str, MetricSpec] = {}
_MATCHERS: dict[str, MatcherSpec] = {}
#: Modules whose import registers the built-ins (imported on first read of a registry).
BUILTIN_MODULES = ("vprbench.scoring.matching", "vprbench.scoring.sequence_descriptors", "vprbench.scoring.metrics")
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,39}$")
_COLUMN = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
_RECALL = re.compile(r"^r_at_[1-9][0-9]*$")
#: ``metrics.csv`` columns that are not metrics (:mod:`vprbench.store.run_format` lists them too).
RESERVED_COLUMNS = frozenset({"dataset", "method", "method_label", "seed", "ref_condition", "query_condition", "pair",
                              "matcher", "n_queries", "n_queries_with_match", "n_unscored", "recall_over", "status",
                              "reason", "inputs_fingerprint", "run_id", "base_method"})


def _where(fn: Callable) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def _same(a: Callable | None, b: Callable) -> bool:
    """One definition: the same function, or one of the same name and module (a file loaded again)."""
    return a is b or (a is not None and _where(a) == _where(b))


def register_metric(column: str, *, label: str, matchers: tuple[str, ...] | list[str] | None = None
                    ) -> Callable[[F], F]:
    """Decorator: ``fn(cell) -> float`` becomes the ``metrics.csv`` column ``column``.

    Raises:
        ConfigError: the column is no lower-case identifier, is a column ``metrics.csv`` already has
            (``r_at_<N>`` included: ``metrics.recall_at`` makes those), or another function holds it.
    """
    def decorate(fn: F) -> F:
        if not callable(fn):
            raise ConfigError(f"@register_metric({column!r}) must decorate a function fn(cell) -> float")
        if not isinstance(column, str) or not _COLUMN.match(column) or column in RESERVED_COLUMNS \
                or (_RECALL.match(column) and column not in ("r_at_1", "r_at_5")):
            raise ConfigError(f"{_where(fn)}: metric column {column!r} cannot be used; a metric column is a lower-case "
                              "identifier such as 'my_metric' that metrics.csv does not have already (r_at_<N> columns "
                              "come from --set metrics.recall_at=N)")
        if not isinstance(label, str) or not label.strip():
            raise ConfigError(f"{_where(fn)}: metric {column!r} needs a label, e.g. label=\"My metric\"")
        held = _METRICS.get(column)
        if held is not None and not _same(held.fn, fn):
            raise ConfigError(f"metric column {column!r} is registered twice: by {_where(held.fn)} and by {_where(fn)}; "
                              "rename one, or leave one plugin out")
        names = None if matchers is None else tuple(matchers)
        if names is not None and (isinstance(matchers, str) or not all(isinstance(m, str) for m in names)):
            raise ConfigError(f"{_where(fn)}: metric {column!r}: matchers must be a tuple of matcher names, "
                              f"e.g. matchers=(\"single\",), not {matchers!r}")
        _METRICS[column] = MetricSpec(column, label, names, fn, _where(fn).startswith("vprbench.scoring."))
        return fn

    return decorate


def register_matcher(name: str, *, title: str, default: bool = True, config: type | None = None,
                     transform: Callable[..., Any] | None = None, distance: str | None = None,
                     sequence: bool = False, fit: Callable[..., Any] | None = None) -> Callable[[F], F]:
    """Decorator: ``fn(D, config) -> MatchResult`` becomes the matcher ``name`` (a row per cell).

    ``default``: whether a run without ``--matchers`` uses it. ``config``: a dataclass of its own
    parameters (``--set NAME.KEY=…``; the instance is ``settings.config_of(NAME)``). ``transform``
    and ``distance``: a sequence-descriptor matcher (:class:`MatcherSpec`). ``sequence``: it
    follows the route order of the frames. ``fit`` (with ``distance``): a matcher learned on the
    training descriptors (:attr:`MatcherSpec.fit`).

    Raises:
        ConfigError: the name is not a file-name word (lower case, digits, ``-``, ``_``), or another
            function holds it.
    """
    def decorate(fn: F) -> F:
        if not callable(fn):
            raise ConfigError(f"@register_matcher({name!r}) must decorate a function fn(D, config) -> MatchResult")
        if not isinstance(name, str) or not _NAME.match(name):
            raise ConfigError(f"{_where(fn)}: matcher name {name!r} cannot be used; a matcher name is a lower-case "
                              "word such as 'my-matcher' (letters, digits, '-', '_'; it names pr/ files)")
        if not isinstance(title, str) or not title.strip():
            raise ConfigError(f"{_where(fn)}: matcher {name!r} needs a title, e.g. title=\"my matching\"")
        held = _MATCHERS.get(name)
        if held is not None and not _same(held.fn, fn):
            raise ConfigError(f"matcher {name!r} is registered twice: by {_where(held.fn)} and by {_where(fn)}; "
                              "rename one, or leave one plugin out")
        if transform is not None and fit is not None:
            raise ConfigError(f"{_where(fn)}: matcher {name!r}: give transform or fit, not both")
        if (transform is None and fit is None) != (distance is None):
            raise ConfigError(f"{_where(fn)}: matcher {name!r}: give transform (or fit) and distance together (or neither)")
        _MATCHERS[name] = MatcherSpec(name, title, fn, _where(fn).startswith("vprbench.scoring."), bool(default),
                                      config, transform, distance,
                                      bool(sequence) or transform is not None or fit is not None, fit)
        return fn

    return decorate


def _builtins() -> None:
    for module in BUILTIN_MODULES:
        importlib.import_module(module)


def metric_specs() -> tuple[MetricSpec, ...]:
    """Every registered metric, built-ins first (column order of ``metrics.csv``)."""
    _builtins()
    return tuple(sorted(_METRICS.values(), key=lambda s: not s.builtin))


def matcher_specs(names: tuple[str, ...] | list[str] | None = None) -> tuple[MatcherSpec, ...]:
    """The matchers of a run, built-ins first (row order of a cell): those named in ``names``
    (``--matchers``), or with ``None`` every registered one that is a ``default``.

    Raises:
        ConfigError: a name that no registered matcher has (the message lists them).
    """
    _builtins()
    specs = sorted(_MATCHERS.values(), key=lambda s: not s.builtin)
    if names is None:
        return tuple(s for s in specs if s.default)
    unknown = [n for n in names if n not in _MATCHERS]
    if unknown:
        raise ConfigError(f"unknown matcher {unknown[0]!r}; known matchers: {', '.join(s.name for s in specs)} "
                          "(see `vprbench list`, or register your own with --plugin FILE.py)")
    return tuple(s for s in specs if s.name in names)


def all_matchers() -> tuple[MatcherSpec, ...]:
    """Every registered matcher, default or not, built-ins first (``vprbench list``)."""
    _builtins()
    return tuple(sorted(_MATCHERS.values(), key=lambda s: not s.builtin))


def matcher_spec(name: str) -> MatcherSpec | None:
    """The registered matcher ``name``, or None."""
    _builtins()
    return _MATCHERS.get(name)


def plugin_metric_columns() -> tuple[str, ...]:
    """Columns of the registered metrics that are not built-ins, in registration order."""
    return tuple(s.column for s in metric_specs() if not s.builtin)


def snapshot() -> tuple[dict, dict]:
    """The registries' state, for :func:`restore` (tests, notebooks trying plugins)."""
    _builtins()
    return dict(_METRICS), dict(_MATCHERS)


def restore(state: tuple[dict, dict]) -> None:
    """Put back a :func:`snapshot`: metrics and matchers registered since are forgotten."""
    for target, saved in zip((_METRICS, _MATCHERS), state):
        target.clear()
        target.update(saved)
