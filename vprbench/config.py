"""Run configuration: a dataclass filled from defaults, a TOML file, then ``--set`` overrides.

TOML layout (every key optional)::

    methods = ["seqslam-sad", "mdfl"]          # or "all"
    datasets = ["synthetic-seasons", "../shared/data/nordland_64x32_dev"]
    seed = 0
    device = "cpu"
    ordered_pairs = false
    single_confidence = "ratio"                # or "distance"

    [matcher]                                  # SeqSLAM parameters
    ds = 10

    [method.mdfl]                              # per-method parameters
    epochs = 5

    [dataset]                                  # parameters for every dataset
    tolerance = 1

    [dataset."nordland_64x32_dev"]             # parameters for one dataset (by name or spec)
    test_frames = 1000

``--set KEY=VALUE`` uses the same keys with dots: ``matcher.ds=12``, ``mdfl.epochs=3``
(``method.mdfl.epochs=3`` also works), ``dataset.tolerance=1``, ``dataset.nordland.test_frames=500``,
``seed=1``.
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .matching import SeqSLAMConfig
from .method import make_config

DEFAULT_DATASET = "synthetic-seasons"


@dataclass
class RunConfig:
    """Everything that determines a run (recorded in ``run.json``)."""

    methods: list[str] = field(default_factory=lambda: ["all"])
    datasets: list[str] = field(default_factory=lambda: [DEFAULT_DATASET])
    seed: int = 0
    device: str = "cpu"
    ordered_pairs: bool = False
    single_confidence: str = "ratio"
    data_root: str | None = None
    plugins: list[str] = field(default_factory=list)
    matcher: SeqSLAMConfig = field(default_factory=SeqSLAMConfig)
    method_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    dataset_config: dict[str, dict[str, Any]] = field(default_factory=dict)  # "*" applies to all

    def dataset_params(self, spec: str) -> dict[str, Any]:
        """Parameters for dataset ``spec``: the ``*`` defaults overridden by its own section."""
        params = dict(self.dataset_config.get("*", {}))
        name = Path(spec).name if ("/" in spec or spec.startswith(".")) else spec
        for key in (spec, name):
            params.update(self.dataset_config.get(key, {}))
        return params

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


SCALARS = {"seed": int, "device": str, "ordered_pairs": bool, "single_confidence": str, "data_root": str}
LISTS = ("methods", "datasets", "plugins")


def _bool(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    if str(value).lower() in ("1", "true", "yes", "on"):
        return True
    if str(value).lower() in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"expected true/false, got {value!r}")


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


def apply_mapping(cfg: RunConfig, data: dict[str, Any], source: str) -> None:
    """Apply a TOML-shaped mapping to ``cfg`` (unknown keys are errors)."""
    for key, value in data.items():
        if key in LISTS:
            setattr(cfg, key, [value] if isinstance(value, str) else list(value))
        elif key in SCALARS:
            setattr(cfg, key, _bool(value) if SCALARS[key] is bool else SCALARS[key](value))
        elif key == "matcher":
            cfg.matcher = make_config(SeqSLAMConfig, {**dataclasses.asdict(cfg.matcher), **value}, "matcher")
        elif key == "method":
            for name, params in value.items():
                cfg.method_config.setdefault(name, {}).update(params)
        elif key == "dataset":
            for name, params in value.items():
                if isinstance(params, dict):
                    cfg.dataset_config.setdefault(name, {}).update(params)
                else:
                    cfg.dataset_config.setdefault("*", {})[name] = params
        else:
            raise ConfigError(
                f"{source}: unknown key {key!r}; known: {', '.join([*LISTS, *SCALARS, 'matcher', 'method', 'dataset'])}"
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
            if parts[0] in LISTS:
                out[parts[0]] = [v.strip() for v in value.split(",") if v.strip()]
            else:
                out[parts[0]] = value
        elif parts[0] == "matcher" and len(parts) == 2:
            out.setdefault("matcher", {})[parts[1]] = value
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


def build_config(toml_path: str | None = None, overrides: list[str] | None = None, **cli: Any) -> RunConfig:
    """Defaults ← TOML file ← CLI options (``cli`` values that are not ``None``) ← ``--set``."""
    cfg = RunConfig()
    if toml_path:
        apply_mapping(cfg, load_toml(toml_path), str(toml_path))
    for key, value in cli.items():
        if value is None:
            continue
        if key in LISTS and isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        setattr(cfg, key, value)
    if overrides:
        apply_mapping(cfg, parse_set(overrides), "--set")
    if cfg.single_confidence not in ("ratio", "distance"):
        raise ConfigError(f"single_confidence must be 'ratio' or 'distance', got {cfg.single_confidence!r}")
    return cfg
