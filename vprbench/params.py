"""One typed configuration path: TOML values and ``--set`` strings → dataclass configs.

Every configurable thing (the matcher, each method, each dataset kind) is a dataclass. Its field
annotations say the type (``int``, ``float``, ``bool``, ``str``, ``X | None``, ``Literal[...]``,
``tuple[...]``, ``list[str]``); a field's metadata may add a declarative range, in the spirit of
scikit-learn's ``_parameter_constraints``::

    @dataclass
    class SeqSLAMConfig:
        ds: int = param(10, ge=1, doc="sequence length in queries")
        speeds: Literal["integer", "stepped"] = "integer"

:func:`build` turns a mapping of raw values (strings from ``--set``, typed values from TOML) into
the dataclass, with one error style for an unknown key, a wrong type and an out-of-range value;
:func:`check` validates an instance built in Python. ``run.json`` and every fingerprint therefore
hold typed values only: ``--set mdfl.epochs=3`` and ``epochs = 3`` in TOML key the same run.
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Literal, Mapping, Union

from vprbench.errors import ConfigError

TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off")
#: Every integer parameter lies in int64 (NumPy's, numba's and torch's integers), whatever its
#: declared range: ``1e20`` for an int field is "not an integer in range", never an overflow.
INT64 = (-(2**63), 2**63 - 1)
#: More frames than any dataset holds (per condition): the upper bound of frame counts and
#: window lengths that only the dataset bounds more tightly (checked again in preflight).
MAX_FRAMES = 10**9
#: Largest image side in pixels a method resizes to (beyond this nothing fits in memory).
MAX_SIDE = 8192
#: Largest batch of frames described or trained at once.
MAX_BATCH = 65536
#: Largest descriptor dimension a method may be asked for.
MAX_DIM = 2**20
#: Largest layer width (channels, hidden units, capsules) of a learned method's network.
MAX_WIDTH = 2**16
#: Most epochs (or epochs between diagnostics) a learned method may be asked to train.
MAX_EPOCHS = 10**6


@dataclass(frozen=True)
class Range:
    """Bounds of a number: ``ge``/``gt`` below, ``le``/``lt`` above (``None``: unbounded)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None

    def violated(self, value: Any) -> str | None:
        """What is wrong with ``value`` (a number, or every item of a list or tuple), or None."""
        if isinstance(value, (list, tuple)):
            return next((f"has an item {item!r} that {why}" for item in value if (why := self.violated(item))), None)
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        for bound, ok, words in ((self.ge, lambda b: value >= b, ">="), (self.gt, lambda b: value > b, ">"),
                                 (self.le, lambda b: value <= b, "<="), (self.lt, lambda b: value < b, "<")):
            if bound is not None and not ok(bound):
                return f"must be {words} {_num(bound)}"
        return None

    def int_span(self) -> tuple[int, int]:
        """The integers allowed: the declared bounds within :data:`INT64`."""
        lo = INT64[0] if self.ge is None and self.gt is None else (
            math.ceil(self.ge) if self.gt is None else math.floor(self.gt) + 1)
        hi = INT64[1] if self.le is None and self.lt is None else (
            math.floor(self.le) if self.lt is None else math.ceil(self.lt) - 1)
        return max(lo, INT64[0]), min(hi, INT64[1])


def _num(bound: float) -> str:
    return str(int(bound)) if float(bound).is_integer() else str(bound)


def param(default: Any = dataclasses.MISSING, *, ge: float | None = None, gt: float | None = None,
          le: float | None = None, lt: float | None = None, doc: str = "",
          default_factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with a declarative range (checked by :func:`check` and :func:`build`)."""
    meta = {"range": Range(ge, gt, le, lt), "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def side(default: Any, doc: str = "input side (px)") -> Any:
    """An image side in pixels: ``1 … MAX_SIDE`` (``None`` allowed where the default is ``None``)."""
    return param(default, ge=1, le=MAX_SIDE, doc=doc)


def batch(default: Any, doc: str = "frames per forward pass (memory only)") -> Any:
    """A batch size in frames: ``1 … MAX_BATCH``."""
    return param(default, ge=1, le=MAX_BATCH, doc=doc)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=False)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin in (tuple, list):
        args = typing.get_args(tp)
        inner = _type_name(args[0]) if args else "value"
        return f"comma-separated {inner}s"
    return {int: "an integer", float: "a number", bool: "true/false", str: "a string",
            type(None): "none"}.get(tp, getattr(tp, "__name__", str(tp)))


class _Bad(Exception):
    """Not of the type; ``args[0]``, if given, the words that say why (e.g. ``is not finite``)."""


def convert(value: Any, tp: Any) -> Any:
    """``value`` (a TOML value or a ``--set`` string) as type ``tp``; raises ``_Bad`` if it is not."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        return _convert_union(value, typing.get_args(tp))
    if origin is Literal:
        return _convert_literal(value, typing.get_args(tp))
    if origin in (tuple, list):
        return _convert_sequence(value, origin, typing.get_args(tp))
    if tp in _SCALARS:
        return _SCALARS[tp](value)
    if tp is type(None):
        if value is None:
            return None
        raise _Bad
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise _Bad


def _convert_union(value: Any, args: tuple) -> Any:
    """``value`` as the first member of ``args`` it converts to (``None`` from ``none`` or empty text
    where ``None`` is a member); the first member's reason if none fits."""
    if type(None) in args and (value is None or (isinstance(value, str) and value.strip().lower() in ("none", ""))):
        return None
    why = None
    for arg in (a for a in args if a is not type(None)):
        try:
            return convert(value, arg)
        except _Bad as exc:
            why = why or (exc.args[0] if exc.args else None)
    raise _Bad(*([why] if why else []))


def _convert_literal(value: Any, choices: tuple) -> Any:
    """The choice ``value`` equals (a non-text choice also from its text, ``--set x=3``)."""
    for c in choices:
        if value == c or (isinstance(value, str) and not isinstance(c, str) and str(c) == value):
            return c
    raise _Bad


def _convert_sequence(value: Any, origin: type, args: tuple) -> tuple | list:
    """A list or tuple (from a TOML array or comma-separated text), each item converted."""
    items = [v.strip() for v in value.split(",") if v.strip()] if isinstance(value, str) else value
    if not isinstance(items, (list, tuple)):
        raise _Bad
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(items) != len(args):
            raise _Bad
        kinds = list(args)
    else:
        kinds = [args[0] if args else Any] * len(items)
    try:
        out = [convert(v, a) for v, a in zip(items, kinds)]
    except _Bad as exc:
        raise _Bad(*([f"has an item that {exc.args[0]}"] if exc.args else [])) from None
    return tuple(out) if origin is tuple else list(out)


def _convert_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in TRUE + FALSE:
        return value.strip().lower() in TRUE
    raise _Bad


def _convert_int(value: Any) -> int:
    """An int within int64 (from an int, a whole float or text; never a bool)."""
    if isinstance(value, bool):
        raise _Bad
    if isinstance(value, int):
        out = value
    elif isinstance(value, float) and value.is_integer():
        out = int(value)
    elif isinstance(value, str):
        try:
            out = int(value.strip())
        except ValueError:
            raise _Bad from None
    else:
        raise _Bad
    if not INT64[0] <= out <= INT64[1]:
        raise _Bad(f"is not an integer in range {INT64[0]}..{INT64[1]}")
    return out


def _convert_float(value: Any) -> float:
    """A finite float (from a number or text; never a bool, NaN or infinity)."""
    if isinstance(value, bool):
        raise _Bad
    if isinstance(value, (int, float)):
        out = float(value)
    elif isinstance(value, str):
        try:
            out = float(value.strip())
        except ValueError:
            raise _Bad from None
    else:
        raise _Bad
    if math.isnan(out):
        raise _Bad
    if math.isinf(out):
        raise _Bad("is not a finite number")
    return out


def _convert_str(value: Any) -> str:
    if isinstance(value, str):
        return value
    raise _Bad


_SCALARS = {bool: _convert_bool, int: _convert_int, float: _convert_float, str: _convert_str}


def _fields(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


def _check_value(owner: str, name: str, value: Any, tp: Any, f: dataclasses.Field, label: str) -> Any:
    shown = f"{label}.{name}" if label else name
    key = f"{owner}.{name}" if owner else name
    rng = f.metadata.get("range") if f.metadata else None
    try:
        typed = convert(value, tp)
    except _Bad as exc:
        words = exc.args[0] if exc.args else f"is not {_type_name(tp)}"
        if rng is not None:  # the declared bounds, not int64's
            words = words.replace("{}..{}".format(*INT64), "{}..{}".format(*rng.int_span()))
        raise ConfigError(f"{shown}={value!r} {words}; e.g. --set {key}={_example(f)}") from None
    problem = rng.violated(typed) if rng else None
    if problem:
        raise ConfigError(f"{shown}={typed!r} {problem}; e.g. --set {key}={_example(f)}")
    return typed


def check_value(name: str, value: Any, tp: Any, f: dataclasses.Field, owner: str = "") -> Any:
    """One value typed as ``tp`` and checked against the field's range (``owner`` = ``--set`` prefix)."""
    return _check_value(owner, name, value, tp, f, owner)


def _example(f: dataclasses.Field) -> str:
    d = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    if d is not dataclasses.MISSING and d is not None:
        return ",".join(map(str, d)) if isinstance(d, (tuple, list)) else str(d).lower() if isinstance(d, bool) else str(d)
    return "…"


def build(cls: type, values: Mapping[str, Any] | None, owner: str, *, label: str | None = None) -> Any:
    """An instance of the dataclass ``cls`` from raw ``values`` (missing keys keep defaults).

    ``owner`` is the ``--set`` prefix (``matcher``, ``mdfl``, ``dataset``); ``label`` what the
    messages call the thing (default ``owner``, e.g. ``dataset 'corridor'``).

    Raises:
        ConfigError: a key is not a field (the message lists the fields), a value is not of the
            field's type, or it is out of the field's range.
    """
    values = dict(values or {})
    fields = _fields(cls)
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{label or owner}: unknown parameter(s) {', '.join(unknown)}; known parameters: "
                          f"{', '.join(fields) or '(none)'}")
    hints = _hints(cls)
    typed = {k: _check_value(owner, k, v, hints[k], fields[k], label or owner) for k, v in values.items()}
    return cls(**typed)


def check(instance: Any, owner: str, *, label: str | None = None) -> None:
    """Validate a dataclass built in Python: every field of its annotated type and in range.

    Values are normalised in place where that is lossless (an ``int`` for a ``float`` field, a
    list for a tuple field), so fingerprints never depend on how a value was spelled.
    """
    hints = _hints(type(instance))
    for name, f in _fields(type(instance)).items():
        value = getattr(instance, name)
        typed = _check_value(owner, name, value, hints[name], f, label or owner)
        if typed is not value:
            object.__setattr__(instance, name, typed)
