"""Everything a run checks before it starts work (docs/architecture.md invariant 5: wrong input fails before
work starts, in one line that names the thing and the fix).

:func:`prepare` loads plugins, resolves the device, builds every selected method and every
method given parameters (so a bad value of an unselected method is still caught), loads the
datasets, and refuses a matcher that cannot score any query of a test split or ground truth
under which every method would look perfect. Nothing here decodes a frame or trains a model.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vprbench.engine.config import RunConfig, matcher_configs, split_variant
from vprbench.plugins.dataset_registry import dataset_config, get_dataset
from vprbench.errors import ConfigError, MethodError, VprbenchError
from vprbench.plugins.containment import kept_process_state, stop_exception
from vprbench.plugins.method import METHOD_OPTION_KEYS, Method, method_options
from vprbench.scoring.matching import SeqSLAMConfig
from vprbench.scoring.pairs import pair_labels
from vprbench.scoring.soft_ground_truth import scored_ground_truth
from vprbench.engine.tasks import Unit
from vprbench.store.path_names import check_unique, name_component
from vprbench.store.run_format import pair_file_names
from vprbench.plugins.method_registry import create_method, list_methods, load_plugin, method_class

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset
    from vprbench.scoring.ground_truth import GroundTruth

#: Dataset name → (reference, query) → the pair's ground truth, as the dataset gives it.
Truths = dict[str, dict[tuple[str, str], "GroundTruth"]]

#: Presets that read a user-supplied root (``--data-root``).
ROOTED_PRESETS = ("nordland", "gtav")


def resolve_method_names(cfg: RunConfig) -> list[str]:
    """Expand ``all`` and check every name (plugins must be loaded first)."""
    names: list[str] = []
    for name in cfg.methods:
        # "all" leaves out methods that need parameters to mean anything (precomputed: a file) unless given some
        every = [n for n in list_methods() if method_class(n).in_all or n in cfg.method_config]
        for n in (every if name == "all" else [name]):
            method_class(split_variant(n)[0])  # raises MethodError with the known names
            if n not in names:
                names.append(n)
    unknown_cfg = sorted(set(cfg.method_config) - set(list_methods()))
    if unknown_cfg:
        raise ConfigError(f"parameters given for unknown method(s) {', '.join(unknown_cfg)}; known: {', '.join(list_methods())}")
    return names


def load_datasets(cfg: RunConfig) -> list["Dataset"]:
    """Open every dataset of the run with its typed parameters; afterwards ``cfg.dataset_config``
    holds, per dataset spec, the typed values given for it (what ``run.json`` and the resume key
    record), whether they came from TOML, ``--set`` or the ``[dataset]`` defaults."""
    out, typed = [], {}
    for spec in cfg.datasets:
        params = cfg.dataset_params(spec)
        if spec in ROOTED_PRESETS and cfg.data_root and "root" not in params:
            params["root"] = cfg.data_root
        config = dataset_config(spec, params)
        typed[spec] = {k: getattr(config, k) for k in params}
        out.append(get_dataset(spec, **params))
    names = [d.name for d in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"two datasets share a name ({', '.join(names)}); give one a name with --set dataset.<spec>.name=…")
    known = {*cfg.datasets, *(Path(s).name for s in cfg.datasets), *names}
    stray = sorted(k for k in cfg.dataset_config if k != "*" and k not in known)
    if stray:  # a typo here would silently leave the dataset at its defaults
        raise ConfigError(f"parameters given for dataset(s) {', '.join(stray)}, which this run does not use; "
                          f"its datasets are {', '.join(cfg.datasets)} (a section names a dataset by name, "
                          "folder name or spec)")
    cfg.dataset_config = typed
    return out


def check_file_names(cfg: RunConfig, datasets: list["Dataset"], methods: list[str]) -> None:
    """Every name that becomes a path is one safe component and no two share a file (docs/architecture.md
    invariant 8; :mod:`vprbench.store.path_names`): dataset names, condition names, the files of
    each condition pair, method folders. Refused here, before any work, with both names."""
    fix = "give it another name with --set dataset.name=NAME (or [dataset.\"<spec>\"] name = …)"
    check_unique({d.name: [name_component(d.name, "dataset name", fix)] for d in datasets}, "datasets", fix)
    for d in datasets:
        cond_fix = "rename the condition's folder, or choose conditions with --set dataset.conditions=…"
        for c in d.conditions:
            name_component(c, f"dataset {d.name!r}: condition", cond_fix)
        check_unique({f"{r} → {q}": pair_file_names(r, q) for r, q in d.condition_pairs(cfg.ordered_pairs)},
                     f"dataset {d.name!r}: condition pairs", cond_fix)
    method_fix = "run one of them, or register it under another name"
    check_unique({m: [name_component(m, "method name", method_fix)] for m in methods}, "methods", method_fix)


def make_method(name: str, cfg: RunConfig, seed: int | None = None) -> Method:
    """Method ``name`` as ``cfg`` configures it, seeded with ``seed`` (default ``cfg.seed``).

    A variant ``base[PARAM=VALUE,…]`` is ``base`` with ``cfg``'s parameters for ``base`` and then
    its own (typed and range-checked like ``--set``)."""
    base, own = split_variant(name)
    params, options = method_options({**(cfg.method_config.get(base) or {}), **own}, base)
    try:
        with kept_process_state(f"method {base!r} (construction)"):
            method = create_method(base, params or None, device=cfg.device, seed=cfg.seed if seed is None else int(seed))
        method.remove_condition = options.remove_condition  # applied by the engine (condition_stage)
        return method
    except VprbenchError:
        raise
    except BaseException as exc:  # noqa: BLE001 - its constructor's own error, in one line
        if stop_exception(exc):
            raise
        raise MethodError(f"method {base!r} cannot be created: {type(exc).__name__}: {exc} (its __init__ failed; "
                          "fix the method, or leave it out of --methods)") from None


class MethodCache:
    """Each (method, seed) of a run built once in this process (:func:`make_method`).

    ``get(name, seed)`` is the run's object for checks, labels and fingerprints; a unit that fits
    it passes its ``dataset``: the first dataset fits that same object, another dataset gets its
    own (a fitted method is fitted on one dataset).
    """

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.built: dict[tuple, Method] = {}
        self.owner: dict[tuple, str] = {}

    def get(self, name: str, seed: str | int | None = None, dataset: str = "") -> Method:
        key: tuple = (name, self.cfg.seed if seed in (None, "") else int(seed))
        if dataset and self.owner.setdefault(key, dataset) != dataset:
            key = (*key, dataset)
        if key not in self.built:
            self.built[key] = make_method(name, self.cfg, key[1])
        return self.built[key]


def method_label(name: str, method: Method) -> str:
    """The name tables show: the method's own label, and for a variant whose label does not
    already say how it differs (e.g. ``mdfl (−L_GAN)``), the label with its parameters."""
    base, own = split_variant(name)
    removed = method.label if method.remove_condition == "none" else f"{method.label} [remove_condition={method.remove_condition}]"
    if not own:  # the condition removed by --set NAME.remove_condition: said in the label as in a variant's
        return removed
    plain = create_method(base, None).label if base != name else method.label
    if method.label != plain:  # its own label names its options, but not the condition removed
        return removed
    return f"{method.label} [{', '.join(f'{k}={v}' for k, v in own.items())}]"


def apply_threads(cfg: RunConfig) -> None:
    """``cfg.threads`` > 0 fixes torch's intra-op threads (float32 sums depend on it)."""
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)


def largest_ds(n_queries: int) -> int:
    """Largest ``ds`` for which SeqSLAM scores a query of ``n_queries`` (odd ``ds`` is made even)."""
    return max((n_queries - 1) // 2 * 2, 0)


def check_matcher_fits(cfg: RunConfig, datasets: list["Dataset"]) -> None:
    """SeqSLAM scores a query only with ``ds/2`` queries either side: refuse test splits too short."""
    need = cfg.matcher.min_queries()
    for spec, ds in zip(cfg.datasets, datasets):
        if "seqslam" in ds.unavailable_matchers():  # not run there: its sequence length does not matter
            continue
        for ref, query in ds.condition_pairs(cfg.ordered_pairs):
            n = len(ds.indices(query, "test"))
            _check_budget(cfg, ds, len(ds.indices(ref, "test")), n)
            if n < need:
                single = (" or score single-image matching alone with --set dataset.ordered=false"
                          if _has_parameter(spec, "ordered") else "")
                if largest_ds(n) < 1:  # ds >= 1 is made even: 2, so SeqSLAM needs 3 frames at least
                    raise ConfigError(
                        f"dataset {ds.name!r}: the test split of {query!r} has {n} frame{'s' if n != 1 else ''}, too "
                        f"few for any sequence (SeqSLAM needs 3 at the least: ds=1 or 2, one frame either side of a "
                        f"query); use more test frames{single}")
                raise ConfigError(
                    f"dataset {ds.name!r}: the test split of {query!r} has {n} frames, but SeqSLAM with ds={cfg.matcher.ds} "
                    f"needs at least {need} to score any query; lower --set matcher.ds=… (at most {largest_ds(n)})"
                    f"{', ' if single else ' or '}use more test frames{single}"
                )


def widest_window(n_ref: int) -> int:
    """Widest contrast or second-best window (``matcher.contrast_window``, ``matcher.r_window``) that
    still differs from a narrower one on ``n_ref`` references: ``±R/2`` rows already cover every
    reference (and the +inf start row) at ``R = 2·(n_ref + 1)``."""
    return 2 * (n_ref + 1)


def check_matcher_windows(cfg: RunConfig, datasets: list["Dataset"]) -> None:
    """The matcher's windows and speeds against the references of every pair (lengths beyond the
    dataset change nothing but the memory they take; the defaults always pass).

    Raises:
        ConfigError: ``contrast_window`` or ``r_window`` wider than :func:`widest_window`, or
            ``v_max·ds`` longer than the references plus two sequence lengths.
    """
    m = cfg.matcher
    defaults = SeqSLAMConfig()
    for ds in datasets:
        seqslam = "seqslam" not in ds.unavailable_matchers()
        for ref, _query in ds.condition_pairs(cfg.ordered_pairs):
            n_ref = len(ds.indices(ref, "test"))
            widest = widest_window(n_ref)
            where = f"dataset {ds.name!r}: the test split of {ref!r} has {n_ref} references"
            for name, value, used in (("contrast_window", m.contrast_window, seqslam and m.enhance),
                                      ("r_window", m.r_window, seqslam or cfg.single_confidence == "ratio")):
                if used and value > max(widest, getattr(defaults, name)):
                    raise ConfigError(f"matcher.{name}={value} is wider than the references: {where}, and ±{name}/2 "
                                      f"covers all of them at {widest}; lower --set matcher.{name}=… (at most {widest})")
            longest = n_ref + 2 * m.even_ds
            if seqslam and m.max_move() > longest:
                raise ConfigError(f"matcher.v_max={m.v_max:g} makes trajectories of {m.max_move():,} references "
                                  f"(v_max·ds), but {where} (a trajectory past the last one is never scored); lower "
                                  f"--set matcher.v_max=… (at most {longest / m.even_ds:g} with ds={m.ds})")


def _check_budget(cfg: RunConfig, ds: "Dataset", n_ref: int, n_query: int) -> None:
    """A cell scored in tiles must fit ``matcher.memory_mb`` (if set) at its smallest chunk, with
    the distance buffers of the hungriest metric: refuse now, not after training."""
    from vprbench.scoring.cell_scoring import TILED_CELLS
    from vprbench.scoring.tiled_plan import DIST_BUFFERS, plan

    if cfg.matcher.memory_mb is None or n_ref * n_query <= TILED_CELLS:
        return
    try:
        plan(n_ref, cfg.matcher, memory_mb=cfg.matcher.memory_mb, metric=max(DIST_BUFFERS, key=DIST_BUFFERS.get))
    except ConfigError as exc:
        raise ConfigError(f"dataset {ds.name!r}: {exc}") from None


def _has_parameter(spec: str, name: str) -> bool:
    """Whether the kind of dataset ``spec`` takes parameter ``name`` (so a hint may suggest it)."""
    try:
        return hasattr(dataset_config(spec, {}), name)
    except Exception:  # noqa: BLE001 - a hint only
        return False


#: Ground truth under which a query's true matches cover more than this share of the references
#: makes every method look good (a tolerance or radius as wide as the split).
MAX_TRUE_SHARE = 0.5


def pair_truths(cfg: RunConfig, datasets: list["Dataset"]) -> Truths:
    """The ground truth of every condition pair of the run, each made once."""
    return {ds.name: {(r, q): ds.ground_truth(r, q) for r, q in ds.condition_pairs(cfg.ordered_pairs)}
            for ds in datasets}


def check_ground_truth(cfg: RunConfig, datasets: list["Dataset"], truths: Truths) -> None:
    """Refuse ground truth that cannot separate methods: true matches covering most references."""
    for ds in datasets:
        for ref, query in ds.condition_pairs(cfg.ordered_pairs):
            gt = truths[ds.name][(ref, query)]
            share = float(np.mean([len(m) for m in gt.matches])) / max(gt.n_ref, 1) if gt.n_query else 0.0
            if share > MAX_TRUE_SHARE:
                raise ConfigError(
                    f"dataset {ds.name!r} ({ref} → {query}): each query has on average {share:.0%} of the "
                    f"{gt.n_ref} references as true matches, so any method would score near-perfectly; lower "
                    "the tolerance (--set dataset.tolerance=…) or radius, or use more test frames"
                )


@dataclass
class Prepared:
    """What :func:`prepare` checked and made, resolved once from the run's configuration: method
    names, datasets, the methods (each built once), per dataset its condition ``pairs`` in run
    order, every pair's ground truth (``truths``, made once; ``scored``: with
    ``metrics.soft_ground_truth`` applied), the ``units`` template (spec, typed parameters,
    recall@N's denominator; each unit adds its method and seed), the learned methods' ``seeds``
    and the run log's ``lines`` about its conditions and pairs."""

    names: list[str]
    datasets: list["Dataset"]
    methods: MethodCache
    truths: Truths
    pairs: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    scored: Truths = field(default_factory=dict)
    units: dict[str, Unit] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=list)
    lines: dict[str, list[str]] = field(default_factory=dict)


def prepare(cfg: RunConfig) -> Prepared:
    """Everything that can be checked before work starts: plugins, device, method names and
    parameters (also of methods given parameters but not selected), datasets, matcher vs. splits.
    ``cfg.device`` is resolved (``auto``).
    """
    from vprbench.plugins.tensors import resolve_device  # torch: only once the configuration itself is valid

    apply_threads(cfg)
    for plugin in cfg.plugins:
        load_plugin(plugin)
    cfg.device = str(resolve_device(cfg.device))
    names = resolve_method_names(cfg)
    for name, config in matcher_configs(cfg):  # unknown matchers, bad parameters: one line now (plugins' are in)
        if name in cfg.matcher_config:  # typed, as run.json records
            cfg.matcher_config[name] = {k: getattr(config, k) for k in cfg.matcher_config[name]}
    methods = MethodCache(cfg)
    for n in dict.fromkeys([*names, *cfg.method_config]):  # bad values surface now, not mid-run
        method = methods.get(n)
        if n in cfg.method_config and dataclasses.is_dataclass(method.config):  # typed, as run.json records
            cfg.method_config[n] = {k: getattr(method if k in METHOD_OPTION_KEYS else method.config, k)
                                    for k in cfg.method_config[n]}
    datasets = load_datasets(cfg)
    check_file_names(cfg, datasets, names)
    check_matcher_fits(cfg, datasets)
    check_matcher_windows(cfg, datasets)
    check_sequence_matchers(cfg, datasets)
    check_condition_removal(names, methods, datasets)
    truths = pair_truths(cfg, datasets)
    check_ground_truth(cfg, datasets, truths)
    soft = cfg.metrics.soft_ground_truth
    return Prepared(names, datasets, methods, truths,
                    pairs={d.name: d.condition_pairs(cfg.ordered_pairs) for d in datasets},
                    scored={d.name: {pair: scored_ground_truth(gt, soft) for pair, gt in truths[d.name].items()}
                            for d in datasets},
                    units={d.name: Unit(spec, dict(cfg.dataset_config.get(spec, {})), d.name,
                                        recall_over=cfg.metrics.over_for(d)) for spec, d in zip(cfg.datasets, datasets)},
                    seeds=cfg.run_seeds(), lines={d.name: describe_conditions(d, cfg, truths) for d in datasets})


def check_condition_removal(names: list[str], methods: MethodCache, datasets: list["Dataset"]) -> None:
    """``remove_condition`` is fitted on training frames of two or more conditions: refuse, before
    work starts, a method that asks for it on a dataset without them."""
    for name in names:
        removal = methods.get(name).remove_condition
        if removal == "none":
            continue
        for ds in datasets:
            conditions = ds.train_conditions() if ds.has_train() else []
            if len(conditions) < 2:
                what = "no training frames" if not conditions else f"one training condition ({conditions[0]})"
                raise ConfigError(f"method {name!r}: remove_condition={removal} is fitted on the training frames of two "
                                  f"or more conditions, and dataset {ds.name!r} has {what}; give it a training split "
                                  "(e.g. --set dataset.test_frames=1000) or leave remove_condition at none")


def check_sequence_matchers(cfg: RunConfig, datasets: list["Dataset"]) -> None:
    """A sequence matcher named in ``--matchers`` (``delta``, ``smooth``) on frames in no route order
    is refused; SeqSLAM, a default, gets an ``n/a`` row there instead (its reason in the run log).

    Raises:
        ConfigError: naming the dataset and the matcher.
    """
    from vprbench.scoring.registry import matcher_specs

    for spec in matcher_specs(cfg.matchers or None):
        if spec.sequence and spec.name in cfg.matchers:
            for ds in datasets:
                if not getattr(ds, "ordered", True):
                    raise ConfigError(f"matcher {spec.name!r} follows the frames' route order, but dataset {ds.name!r} "
                                      "is a retrieval layout in no route order; leave it out of --matchers (or, if its "
                                      "frames are in route order, declare it with --set dataset.ordered=true)")


def describe_conditions(ds: "Dataset", cfg: RunConfig, truths: Truths) -> list[str]:
    """Lines for the run log: which condition is the reference, in which order frames are taken."""
    pairs = ds.condition_pairs(cfg.ordered_pairs)
    labels = pair_labels(ds.conditions, pairs)
    if cfg.ordered_pairs:
        order = f"conditions {', '.join(ds.conditions)} (every ordered pair)"
    elif len(ds.conditions) == 2:
        order = f"reference {ds.conditions[0]}, query {ds.conditions[1]}"
    else:
        order = f"conditions {', '.join(ds.conditions)} (in each pair the earlier-named one is the reference)"
    lines = [f"[{ds.name}] {order}; pairs: " + ", ".join(f"{labels[p]} = {p[0]} → {p[1]}" for p in pairs)]
    lines += [f"[{ds.name}] {m}: n/a — {why}" for m, why in ds.unavailable_matchers().items()]
    for ref, query in pairs:
        gt = truths[ds.name][(ref, query)]
        missing = gt.n_query - int(gt.has_match.sum())
        if missing:
            lines.append(f"[{ds.name}] {labels[(ref, query)]}: {missing} of {gt.n_query} queries have no true match "
                         "(they stay in the PR curve as possible false positives)")
    return lines


def dataset_notes(ds: "Dataset", shown: set[str]) -> list[str]:
    """The dataset's notes (reference, frame order, ignored files, mixed sizes) not yet shown."""
    new = [n for n in getattr(ds, "order_notes", []) if n not in shown]
    shown.update(new)
    return [f"[{ds.name}] {n}" for n in new]
