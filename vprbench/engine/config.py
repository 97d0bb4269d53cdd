"""Run configuration: a dataclass filled from defaults, a TOML file, then ``--set`` overrides.

TOML layout (every key optional)::

    methods = ["seqslam-sad", "mdfl"]          # or "all"
    datasets = ["synthetic-seasons", "../shared/data/nordland_64x32_dev"]
    seed = 0
    seeds = [0, 1, 2]                          # learned methods once per seed (default: [seed])
    threads = 1                                # torch threads (default 1; 0 = torch's default, one per core)
    device = "cpu"
    executor = "local"                         # or "ray" (ray_address = "HOST:6379" for a cluster)
    jobs = 2                                   # worker processes of the local executor (default: the CPU count)
    ordered_pairs = false
    single_confidence = "ratio"                # or "distance"

    [matcher]                                  # SeqSLAM parameters
    ds = 10
    memory_mb = 4096                           # tiled matcher's budget (unset: half the available memory, at most 2 GiB)

    [metrics]                                  # what metrics.csv reports
    recall_at = [1, 5, 10, 20]                 # recall@N columns (1 and 5 always)
    recall_over = "layout"                     # recall@N over "matchable" queries, "all", or the layout's
    soft_ground_truth = "mask"                 # GTsoft: "mask" (VPR_Tutorial's createPR), "hard" or "skip"

    [method.mdfl]                              # per-method parameters
    epochs = 5

    [dataset]                                  # parameters for every dataset
    tolerance = 1

    [dataset."nordland_64x32_dev"]             # parameters for one dataset (by name or spec)
    test_frames = 1000

``--set KEY=VALUE`` uses the same keys with dots: ``matcher.ds=12``, ``mdfl.epochs=3``
(``method.mdfl.epochs=3`` also works), ``dataset.tolerance=1``, ``dataset.nordland.test_frames=500``,
``seed=1``, ``metrics.recall_at=1,5,10,20``, ``metrics.recall_over=all``.
"""
from __future__ import annotations

import dataclasses
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from vprbench.errors import ConfigError
from vprbench.scoring.matching import SeqSLAMConfig
from vprbench.plugins.method import make_config
from vprbench.params import check_value as params_check_value
from vprbench.params import MAX_FRAMES, param
from vprbench.store.run_format import DEFAULT_RECALL_AT, recall_ns

DEFAULT_DATASET = "synthetic-seasons"


@dataclass
class MetricsConfig:
    """What ``metrics.csv`` reports besides AUC, R@100P and EP.

    Attributes:
        recall_at: the N of the recall@N columns (``r_at_<N>``, single-image matching); R@1 and
            R@5 are always reported, so the default output keeps exactly those two. Stored
            sorted, without repeats.
        recall_over: recall@N's denominator: ``matchable`` (the queries with a true match, as
            VPR_Tutorial's ``recallAtK`` and the MDFL/SeqSLAM literature), ``all`` (every query,
            as VPR-methods-evaluation and VPR-Bench), or ``layout`` (default): what the dataset's
            own community publishes — ``all`` for the VPR-datasets-downloader and VPR-Bench
            layouts, ``matchable`` for the others (:attr:`Dataset.recall_over`). Recorded per
            dataset in ``run.json`` and per row in ``metrics.csv``; the PR curve (AUC, R@100P,
            EP) always divides by the matchable queries.
        soft_ground_truth: what a best match on a soft-only reference of ``GTsoft`` means
            (VPR_Tutorial's layout; :mod:`vprbench.scoring.soft_ground_truth`): ``mask``
            (default; the tutorial's ``createPR``: soft-only references are no candidates for the
            best match), ``hard`` (``GTsoft`` is the ground truth; the tutorial's current advice),
            or ``skip`` (vprbench ≤ 0.1: the query leaves the PR sweep). Datasets without soft
            ground truth give the same numbers under every value.
    """

    recall_at: list[int] = param(default_factory=lambda: list(DEFAULT_RECALL_AT), ge=1, le=MAX_FRAMES,
                                 doc="the N of the recall@N columns")
    recall_over: Literal["layout", "matchable", "all"] = "layout"
    soft_ground_truth: Literal["mask", "hard", "skip"] = "mask"

    def __post_init__(self) -> None:  # typed and range-checked where it enters (make_config, vprbench.params)
        self.recall_at = list(recall_ns(self.recall_at))

    def over_for(self, dataset: Any) -> str:
        """recall@N's denominator on ``dataset``: the setting, or with ``layout`` the dataset's own
        (``dataset.recall_over``; ``matchable`` for a dataset that declares none)."""
        if self.recall_over != "layout":
            return self.recall_over
        return getattr(dataset, "recall_over", "matchable")


@dataclass
class RunConfig:
    """Everything that determines a run (recorded in ``run.json``)."""

    methods: list[str] = field(default_factory=lambda: ["all"])
    datasets: list[str] = field(default_factory=lambda: [DEFAULT_DATASET])
    seed: int = param(0, ge=0, lt=2**32, doc="seed for learned methods and sampling (NumPy's and torch's range)")
    #: Seeds of the learned methods: each learned method is trained and scored once per seed;
    #: methods that learn nothing run once. Empty = ``[seed]``.
    seeds: list[int] = param(default_factory=list, ge=0, lt=2**32, doc="seeds of the learned methods (checked by _seed_list)")
    #: torch intra-op threads: 1 by default (:mod:`vprbench.engine.threads` says why), ``0`` =
    #: torch's default for this machine (one per core). Recorded either way: float32 reductions
    #: depend on it, so a rerun with the same value reproduces the bytes.
    threads: int = param(1, ge=0, le=1024, doc="torch threads (default 1; 0 = torch's default, one per core)")
    device: str = "cpu"
    ordered_pairs: bool = False
    single_confidence: Literal["ratio", "distance"] = "ratio"
    data_root: str | None = None
    plugins: list[str] = field(default_factory=list)
    #: Where the stage calls run: ``local`` (this machine) or ``ray`` (a Ray cluster; see
    #: :mod:`vprbench.engine.executors`). Neither changes a number, so neither is part of the run's key.
    executor: Literal["local", "ray"] = "local"
    ray_address: str | None = None  # ``ray.init(address=…)``; None: a local Ray instance
    #: Worker processes of the local executor (:mod:`vprbench.engine.executors`): ``0`` = the CPU
    #: count divided by ``threads`` (``1`` for a CUDA device), ``1`` = every stage call in this
    #: process. The same numbers for every value.
    jobs: int = param(0, ge=0, le=1024, doc="worker processes of the local executor (0 = the CPU count; 1 = this process only)")
    matcher: SeqSLAMConfig = field(default_factory=SeqSLAMConfig)
    #: The matchers every cell is scored with (``--matchers``; :mod:`vprbench.scoring.registry`);
    #: empty: the default ones (``seqslam``, ``single`` and every plugin's).
    matchers: list[str] = field(default_factory=list)
    #: Each matcher's own parameters (``--set delta.window=8``, TOML ``[matcher.delta]``).
    matcher_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    method_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    dataset_config: dict[str, dict[str, Any]] = field(default_factory=dict)  # "*" applies to all

    def dataset_params(self, spec: str) -> dict[str, Any]:
        """Parameters for dataset ``spec``: the ``*`` defaults overridden by its own section."""
        params = dict(self.dataset_config.get("*", {}))
        name = Path(spec).name if ("/" in spec or spec.startswith(".")) else spec
        for key in (spec, name):
            params.update(self.dataset_config.get(key, {}))
        return params

    def run_seeds(self) -> list[int]:
        """The seeds a learned method runs with (``seeds``, or ``[seed]`` when none are given)."""
        return list(self.seeds) or [self.seed]


SCALARS = ("seed", "threads", "device", "ordered_pairs", "single_confidence", "data_root", "executor", "ray_address",
           "jobs")
#: Fields that say where a run executes, not what it computes (left out of its config fingerprint).
EXECUTION_KEYS = ("executor", "ray_address", "jobs")
#: Keys that were removed, and what replaces them (one line naming it, not "unknown key").
REMOVED = {"overlap": "overlap (--no-overlap) was removed with the describing-ahead process it turned off; use "
                      "jobs = 1 (--jobs 1) to run every stage call in this process"}
LISTS = ("methods", "datasets", "plugins", "matchers")
DEVICE_PATTERN = re.compile(r"^(cpu|auto|cuda(:\d+)?)$")


def _scalar(key: str, value: Any, source: str) -> Any:
    """Type- and range-check one top-level scalar (TOML value or ``--set`` string), from the
    :class:`RunConfig` annotations like every other parameter (:mod:`vprbench.params`)."""
    f = next(f for f in dataclasses.fields(RunConfig) if f.name == key)
    try:
        typed = params_check_value(key, value, typing.get_type_hints(RunConfig)[key], f)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if key == "device" and not DEVICE_PATTERN.match(typed):
        raise ConfigError(f"{source}: unknown device {typed!r}; use cpu, cuda, cuda:N or auto")
    return typed


def _name_list(key: str, value: Any, source: str) -> list[str]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, (list, tuple)) or not all(isinstance(v, str) and v.strip() for v in items):
        raise ConfigError(f"{source}: {key} must be a name or a list of names (strings), got {value!r}; "
                          f'e.g. {key} = ["a", "b"]')
    if not items and key != "plugins":
        raise ConfigError(f"{source}: {key} is empty; name at least one (see `vprbench list`)")
    return [v.strip() for v in items]


def _seed_list(value: Any, source: str) -> list[int]:
    """``seeds``: a list of integers (TOML ``[0, 1, 2]``, CLI ``0,1,2``), distinct, in NumPy's range."""
    items = value.split(",") if isinstance(value, str) else value
    if isinstance(items, list) and not items:
        return []  # as run.json records "no seeds given": the run's seed alone
    if isinstance(items, int) and not isinstance(items, bool):
        items = [items]
    try:
        seeds = [int(str(v).strip()) for v in items if str(v).strip()]
    except (TypeError, ValueError):
        seeds = None
    if not seeds or any(not 0 <= s < 2**32 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ConfigError(f"{source}: seeds must be distinct integers in 0..2**32-1, got {value!r}; "
                          "e.g. --seeds 0,1,2,3,4 or seeds = [0, 1, 2, 3, 4]")
    return seeds


def _table(key: str, value: Any, source: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {key} must be a table of parameters, got {value!r}; "
                          f"e.g. [{key}] on its own line followed by name = value lines")
    return value


def load_toml(path: str | Path) -> dict[str, Any]:
    """The TOML file at ``path`` as a mapping. UTF-8, with or without a byte-order mark (editors
    on Windows add one; TOML itself does not allow it, so it is dropped here)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"--config {path} is a folder; give the TOML file itself, e.g. --config {path / 'run.toml'}")
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    data = path.read_bytes()
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(f"config file {path} is UTF-16 text (it starts with a UTF-16 byte-order mark); save it as "
                          "UTF-8, e.g. in PowerShell: Get-Content run.toml | Set-Content -Encoding utf8 run.toml")
    try:
        text = data.decode("utf-8-sig")  # a UTF-8 byte-order mark is dropped
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {path} is not UTF-8 text (byte {exc.start} is {data[exc.start]:#04x}); "
                          "save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


def apply_mapping(cfg: RunConfig, data: dict[str, Any], source: str) -> None:
    """Apply a TOML-shaped mapping to ``cfg``; unknown keys and wrong types are one-line errors."""
    for key, value in data.items():
        if key == "seeds":
            cfg.seeds = _seed_list(value, source)
        elif key in LISTS:
            setattr(cfg, key, _name_list(key, value, source))
        elif key in SCALARS:
            setattr(cfg, key, _scalar(key, value, source))
        elif key in REMOVED:
            raise ConfigError(f"{source}: {REMOVED[key]}")
        elif key == "matcher":
            table = dict(_table(key, value, source))
            for name in [k for k, v in table.items() if isinstance(v, dict)]:
                cfg.matcher_config.setdefault(name, {}).update(_table(f"matcher.{name}", table.pop(name), source))
            cfg.matcher = make_config(SeqSLAMConfig, {**dataclasses.asdict(cfg.matcher), **table}, "matcher")
        elif key == "metrics":
            cfg.metrics = make_config(MetricsConfig, {**dataclasses.asdict(cfg.metrics), **_table(key, value, source)},
                                      "metrics")
        elif key == "method":
            for name, params in _table(key, value, source).items():
                cfg.method_config.setdefault(name, {}).update(_table(f"method.{name}", params, source))
        elif key == "dataset":
            for name, params in _table(key, value, source).items():
                if isinstance(params, dict):
                    cfg.dataset_config.setdefault(name, {}).update(params)
                else:
                    cfg.dataset_config.setdefault("*", {})[name] = params
        else:
            raise ConfigError(
                f"{source}: unknown key {key!r}; known: {', '.join([*LISTS, 'seeds', *SCALARS, 'matcher', 'metrics', 'method', 'dataset'])}"
            )


def parse_set(items: list[str]) -> dict[str, Any]:
    """Turn ``["mdfl.epochs=3", "dataset.tolerance=1"]`` into a TOML-shaped mapping."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set mdfl.epochs=3")
        parts = key.split(".")
        if len(parts) == 1:
            if parts[0] in LISTS or parts[0] == "seeds":
                out[parts[0]] = _split(value)
            else:
                out[parts[0]] = value
        elif parts[0] in ("matcher", "metrics") and len(parts) == 2:
            out.setdefault(parts[0], {})[parts[1]] = value
        elif (parts[0] == "matcher" and len(parts) == 3) or (len(parts) == 2 and _configurable_matcher(parts[0])):
            name, param_name = parts[-2], parts[-1]
            out.setdefault("matcher", {}).setdefault(name, {})[param_name] = value
        elif parts[0] == "dataset":
            ds = out.setdefault("dataset", {})
            if len(parts) == 2:
                ds[parts[1]] = value
            else:
                ds.setdefault(".".join(parts[1:-1]), {})[parts[-1]] = value
        else:
            if parts[0] == "method":
                parts = parts[1:]
            if len(parts) != 2:
                raise ConfigError(f"--set {item!r}: use METHOD.PARAM=VALUE, e.g. --set mdfl.epochs=3")
            out.setdefault("method", {}).setdefault(parts[0], {})[parts[1]] = value
    return out


def _configurable_matcher(name: str) -> bool:
    """A registered matcher with parameters of its own (``delta``, ``smooth``): ``--set NAME.KEY=…``
    reaches it rather than a method of that name."""
    from vprbench.scoring.registry import matcher_spec

    spec = matcher_spec(name)
    return spec is not None and spec.config is not None


def matcher_configs(cfg: RunConfig) -> tuple[tuple[str, Any], ...]:
    """``((name, config), …)`` of the run's matchers that take parameters, typed and range-checked
    (:class:`~vprbench.scoring.settings.CellSettings`'s ``matcher_configs``).

    Raises:
        ConfigError: an unknown matcher, parameters for a matcher that takes none or is not used,
            an unknown parameter or a value out of range.
    """
    from vprbench.scoring.registry import matcher_specs

    specs = {s.name: s for s in matcher_specs(cfg.matchers or None)}
    for name in cfg.matcher_config:
        if name not in specs:
            raise ConfigError(f"matcher.{name}: {name!r} is not a matcher of this run ({', '.join(specs)}); add it to "
                              f"--matchers, or drop its parameters")
        if specs[name].config is None:
            raise ConfigError(f"matcher.{name}: matcher {name!r} takes no parameters")
    return tuple((n, make_config(s.config, cfg.matcher_config.get(n, {}), n)) for n, s in specs.items()
                 if s.config is not None)


def learned_matchers(cfg: RunConfig) -> list[Any]:
    """The run's matchers that are learned on training descriptors (``seqnet``…; none by default)."""
    from vprbench.scoring.registry import matcher_specs

    return [s for s in matcher_specs(cfg.matchers or None) if s.fit is not None]


def build_config(toml_path: str | None = None, overrides: list[str] | None = None, **cli: Any) -> RunConfig:
    """Defaults ← TOML file ← CLI options (``cli`` values that are not ``None``) ← ``--set``.

    Every value is type- and range-checked here, before anything is loaded or trained.
    """
    cfg = RunConfig()
    if toml_path:
        apply_mapping(cfg, load_toml(toml_path), str(toml_path))
    given = {k: v for k, v in cli.items() if v is not None}
    unknown = sorted(set(given) - set(LISTS) - set(SCALARS) - set(REMOVED) - {"seeds"})
    if unknown:
        raise TypeError(f"build_config: unknown option(s) {', '.join(unknown)}")
    apply_mapping(cfg, {k: _split(v) if k in LISTS and isinstance(v, str) else v for k, v in given.items()},
                  "command line")
    if overrides:
        apply_mapping(cfg, parse_set(overrides), "--set")
    return cfg


def _split(text: str) -> list[str]:
    """Comma-separated names; commas inside ``[…]`` belong to a method variant
    (``mdfl[w_gan=0,w_cond=0]``) and do not split."""
    items, depth, current = [], 0, ""
    for ch in text:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            items.append(current)
            current = ""
        else:
            current += ch
    items.append(current)
    return [v.strip() for v in items if v.strip()]


def split_variant(name: str) -> tuple[str, dict[str, str]]:
    """``"mdfl[w_gan=0,descriptor=z]"`` → ``("mdfl", {"w_gan": "0", "descriptor": "z"})``: a method
    *variant* is its registered method with some parameters set, run and reported under its
    full name beside the plain method (ablations in one run, paired against each other).

    Raises:
        ConfigError: brackets that do not close, or an item that is not ``PARAM=VALUE``.
    """
    base, sep, rest = name.partition("[")
    if not sep:
        if "]" in name:
            raise ConfigError(f"method {name!r}: ']' without '['; a variant is written NAME[PARAM=VALUE,…]")
        return name, {}
    if not rest.endswith("]") or "[" in rest or not base.strip():
        raise ConfigError(f"method {name!r}: a variant is written NAME[PARAM=VALUE,…], e.g. mdfl[w_gan=0]")
    params: dict[str, str] = {}
    for item in _split(rest[:-1]):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"method {name!r}: {item!r} is not PARAM=VALUE; e.g. mdfl[w_gan=0]")
        params[key.strip()] = value.strip()
    if not params:
        raise ConfigError(f"method {name!r}: empty brackets; write the plain name, or NAME[PARAM=VALUE,…]")
    return base.strip(), params
