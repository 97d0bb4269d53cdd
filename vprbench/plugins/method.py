"""The descriptor-method plugin interface.

A method turns uint8 frames into one float32 descriptor per frame. Learned methods also ``fit``
on a :class:`TrainSet`. Everything that determines a method lives in its ``config`` dataclass,
so :func:`Method.fingerprint` can key descriptor and checkpoint caches.

Writing a method takes a few lines::

    from dataclasses import dataclass
    import numpy as np
    from vprbench import Method, register_method

    @dataclass
    class TinyConfig:
        size: int = 16

    @register_method("tiny")
    class Tiny(Method):
        metric = "cosine"
        config_class = TinyConfig

        @property
        def input_size(self):
            return (self.config.size, self.config.size)

        def describe(self, frames):
            return frames.reshape(len(frames), -1).astype(np.float32)
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from vprbench.errors import ConfigError, MethodError
from vprbench.scoring.distances import METRICS

Metric = Literal["l1", "l2", "cosine"]
ColorMode = Literal["rgb", "gray"]
COLOR_MODES = ("rgb", "gray")


@dataclass
class TrainSet:
    """Training frames of one dataset, mixed across conditions.

    Attributes:
        frames: ``(N, H, W, C)`` uint8, at the method's ``input_size``; ``C`` is 3 for
            ``color == "rgb"`` (RGB order) and 1 for ``"gray"``.
        conditions: ``(N,)`` int64 condition label of each frame, indexing ``condition_names``.
        condition_names: names of the conditions, e.g. ``["spring", "summer", "fall", "winter"]``.
        places: ``(N,)`` int64 place index of each frame (frame index along the route), or ``None``
            where the dataset has no place correspondence across conditions.
        dataset: name of the dataset the frames come from (for logs only).
    """

    frames: np.ndarray
    conditions: np.ndarray
    condition_names: list[str]
    places: np.ndarray | None = None
    dataset: str = ""

    def __post_init__(self) -> None:
        if self.frames.ndim != 4 or self.frames.dtype != np.uint8:
            raise ValueError(f"TrainSet.frames must be (N, H, W, C) uint8, got {self.frames.shape} {self.frames.dtype}")
        if len(self.conditions) != len(self.frames):
            raise ValueError("TrainSet.conditions must have one label per frame")

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def n_conditions(self) -> int:
        return len(self.condition_names)


@dataclass
class FitReport:
    """What :meth:`Method.fit` hands back for the run record.

    Attributes:
        log: one dict per epoch (loss terms, accuracies), written to ``training/``.
        resumed_seconds: wall time of epochs done before an interruption this fit resumed from.
        diagnostics: end-of-training measures computed on the *training* frames only (linear
            probes, retrieval on a validation slice, …), JSON-able values; a ``numpy`` uint8
            image under a key ending in ``_image`` is written as a PNG beside them.
    """

    log: list[dict[str, float]] = field(default_factory=list)
    resumed_seconds: float = 0.0
    diagnostics: dict[str, Any] = field(default_factory=dict)


@dataclass
class MethodOptions:
    """What the engine does with any method's descriptors, given like its own parameters
    (``effnet-lite0[remove_condition=inlp]``, ``--set effnet-lite0.remove_condition=inlp``, TOML
    ``[method.effnet-lite0]``); every method, plugins too, takes them."""

    #: Remove the condition from the descriptors before matching: ``none`` (default) or ``inlp``
    #: (iterative nullspace projection fitted on the training split's descriptors, applied to the
    #: test descriptors; docs/condition-invariance.md).
    remove_condition: Literal["none", "inlp"] = "none"


#: The keys of :class:`MethodOptions`: taken out of a method's parameters before it is built.
METHOD_OPTION_KEYS = tuple(f.name for f in dataclasses.fields(MethodOptions))


def method_options(params: dict[str, Any], owner: str) -> tuple[dict[str, Any], MethodOptions]:
    """``params`` split into the method's own and the typed, checked :class:`MethodOptions`.

    Raises:
        ConfigError: an option's value is not one it takes (the message names it and the choices).
    """
    own = {k: v for k, v in params.items() if k not in METHOD_OPTION_KEYS}
    return own, make_config(MethodOptions, {k: params[k] for k in METHOD_OPTION_KEYS if k in params}, owner)


@dataclass
class NoConfig:
    """Config of a method without parameters."""


class Method:
    """Base class of descriptor methods (see the module docstring for an example).

    Class attributes a subclass sets:
        name: registry key, e.g. ``"seqslam-sad"`` (set by :func:`register_method`).
        metric: distance the descriptors are compared with: ``"l1"``, ``"l2"`` or ``"cosine"``.
        config_class: dataclass of the method's parameters.
        learned: ``True`` if :meth:`fit` learns something (the runner then caches a checkpoint).
        color: ``"rgb"`` or ``"gray"`` frames wanted by :meth:`describe` and :meth:`fit`.

    Instances take ``config`` (a ``config_class`` instance, a dict, or ``None`` for defaults),
    ``device`` (``"cpu"`` or ``"cuda"``) and ``seed``. The runner passes :meth:`fit` a
    ``workdir``; learned methods save per-epoch checkpoints there so that an interrupted training
    resumes, and return a :class:`FitReport`.
    """

    name: ClassVar[str] = ""
    metric: ClassVar[Metric] = "l2"
    config_class: ClassVar[type] = NoConfig
    learned: ClassVar[bool] = False
    color: ClassVar[ColorMode] = "rgb"
    batch_size: int = 64
    #: Whether descriptors can differ between devices (float kernels on CPU vs CUDA); such
    #: methods' descriptor caches are keyed by the device. Pure NumPy methods set ``False``.
    device_dependent: ClassVar[bool] = True
    #: ``False`` for methods that look descriptors up by image name instead of computing them from
    #: pixels (``precomputed``): the runner then calls :meth:`describe_images` and loads no frame.
    reads_frames: ClassVar[bool] = True
    #: ``False``: ``--methods all`` includes the method only where it is given parameters
    #: (``precomputed`` needs a file).
    in_all: ClassVar[bool] = True
    #: What the engine removes from this method's descriptors before matching (``none`` or
    #: ``inlp``; ``NAME[remove_condition=inlp]``): set by the run, not by the method; part of
    #: :meth:`fingerprint` where not ``none``, never of :meth:`training_fingerprint`.
    remove_condition: str = "none"

    def __init__(self, config: Any = None, *, device: str = "cpu", seed: int = 0) -> None:
        owner = self.name or type(self).__name__
        if self.color not in COLOR_MODES:
            raise MethodError(f"method {owner!r}: color = {self.color!r} is not supported; set color to "
                              f"{' or '.join(map(repr, COLOR_MODES))} (frames are always delivered in RGB order)")
        if self.metric not in METRICS:
            raise MethodError(f"method {owner!r}: metric = {self.metric!r} is not supported; use one of "
                              f"{', '.join(map(repr, METRICS))}")
        self.config = make_config(self.config_class, config, owner)
        self.device = device
        self.seed = seed
        #: One dict per epoch of the last fit (kept in checkpoints by learned methods).
        self.training_log: list[dict[str, float]] = []

    # ----------------------------------------------------------------------------------- contract
    @property
    def input_size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels of the frames :meth:`describe` expects."""
        return (64, 64)

    @classmethod
    def availability(cls) -> str | None:
        """Why the method cannot run on this machine (e.g. missing weights), or ``None`` if it can.

        Shown by ``vprbench list``; must be cheap and must not download anything.
        """
        return None

    @property
    def label(self) -> str:
        """Human-readable name shown in tables; variants (e.g. random weights) say so here."""
        return self.name

    def fit(self, train: TrainSet, workdir: Path | None = None) -> FitReport | None:
        """Learn from training frames. Methods that learn nothing keep this no-op.

        Args:
            train: the training frames (at :attr:`input_size`, :attr:`color`) and labels.
            workdir: a folder of its own where a long training may keep resumable state (the
                runner gives one per checkpoint; ``None``: nowhere, train in one go).

        Returns:
            What the runner records (per-epoch log, seconds of resumed epochs), or ``None``.
        """
        return None

    def prepare(self) -> Any:
        """Load what :meth:`describe` needs (e.g. pretrained weights) before any frame is loaded.

        This is the one way to say "cannot run here": raise :class:`MethodUnavailable` with the
        reason (the runner skips the method with it). The default raises it when the cheap
        class-level probe :meth:`availability` gives a reason.

        Raises:
            MethodUnavailable: the method cannot run here; the runner then skips it early.
        """
        reason = type(self).availability()
        if reason:
            from vprbench.errors import MethodUnavailable

            raise MethodUnavailable(f"{self.name}: {reason}")

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """Describe frames.

        Args:
            frames: ``(N, H, W, C)`` uint8 at :attr:`input_size`, ``C`` as in :attr:`color`.

        Returns:
            ``(N, D)`` float32 descriptors, deterministic, computed without gradients.
        """
        raise NotImplementedError

    def describe_images(self, names: list[str]) -> np.ndarray:
        """Descriptors of the frames named ``names`` (:meth:`Dataset.image_names`), for methods
        with ``reads_frames = False``; ``(len(names), D)`` float32."""
        raise NotImplementedError(f"method {self.name!r} reads frames; call describe()")

    def test_metrics(self, frames_by_condition: dict[str, np.ndarray]) -> dict[str, float]:
        """Optional extra measures on the *test* frames, e.g. a condition classifier's accuracy.

        Args:
            frames_by_condition: condition name → ``(N, H, W, C)`` uint8 test frames, in the
                dataset's condition order (the same order as ``TrainSet.condition_names``).

        Returns:
            name → value; recorded in ``methods.csv`` (column ``extra``) and ``run.json``.
        """
        return {}

    def state_dict(self) -> dict[str, Any]:
        """Learned state for checkpoints (empty for methods that learn nothing)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""

    # ---------------------------------------------------------------------------------- helpers
    def config_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self.config) if dataclasses.is_dataclass(self.config) else {}

    def fingerprint(self, *, exclude: tuple[str, ...] = ()) -> str:
        """Short hash of everything that determines descriptors: class, config, seed, version.

        ``exclude`` leaves config fields out (see :meth:`training_fingerprint`).
        """
        payload = {
            "class": f"{type(self).__module__}.{type(self).__qualname__}",
            "name": self.name,
            "config": {k: v for k, v in self.config_dict().items() if k not in exclude},
            "seed": self.seed if self.learned else None,
            "version": getattr(self, "version", 1),
            "code": code_identity(type(self)),
        }
        if self.remove_condition != "none" and "remove_condition" not in exclude:  # the default keeps its key
            from vprbench.plugins.condition import INLP_VERSION

            payload["remove_condition"] = self.remove_condition
            payload["remove_condition_version"] = INLP_VERSION  # a projection fitted by older code is not this one
        blob = json.dumps(payload, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    #: Config fields that change only what :meth:`describe` returns from the learned weights
    #: (e.g. MDFL's ``descriptor = "z"`` vs ``"z_G"``): they do not key the checkpoint.
    describe_only_params: ClassVar[tuple[str, ...]] = ()

    def training_fingerprint(self) -> str:
        """Key of the checkpoint cache: everything that determines the learned weights."""
        return self.fingerprint(exclude=(*self.describe_only_params, "remove_condition"))

    def runtime_identity(self) -> dict[str, Any]:
        """What besides config and code can change this method's numbers: for torch methods
        (``device_dependent``) the torch version, its thread count and the device. Keys the
        descriptor and checkpoint caches; recorded in ``run.json``."""
        if not self.device_dependent:
            return {}
        import torch

        return {"torch": str(torch.__version__), "threads": torch.get_num_threads(), "device": str(self.device)}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, config={self.config!r})"


@functools.lru_cache(maxsize=None)
def code_identity(cls: type) -> dict[str, Any]:
    """What identifies a method's code: the installed vprbench version and a hash of the source
    files the class and its bases come from (for built-ins every ``.py`` file under ``methods/``,
    which they share; for a plugin its file, or its package), so that editing a plugin file or an
    editable install keys new caches. Computed once per class.
    """
    import inspect
    import sys
    from importlib.metadata import PackageNotFoundError, version

    try:
        pkg_version = version("vprbench")
    except PackageNotFoundError:
        pkg_version = None
    files: set[Path] = set()
    for klass in cls.__mro__:  # the class and the method classes it builds on (e.g. a shared CNN base)
        if klass is Method or klass is object or klass.__module__ == "builtins":
            continue
        try:
            source = Path(inspect.getsourcefile(klass) or "")
        except (TypeError, OSError):
            continue
        if not source.is_file():
            continue
        files.add(source)
        if klass.__module__.startswith("vprbench.methods."):
            # Built-ins share code (adversarial blocks, CNN trunks): any edit under methods/ counts.
            root = Path(sys.modules["vprbench.methods"].__file__).parent
            files.update(root.rglob("*.py"))
        elif source.name == "__init__.py":  # a plugin package: its own modules
            files.update(source.parent.rglob("*.py"))
    from vprbench.plugins.method_listing import without_declaration

    digest = hashlib.sha256()
    for f in sorted(files):
        digest.update(f.name.encode())
        digest.update(without_declaration(f.read_bytes()))  # the listing metadata is not code
    return {"vprbench": pkg_version, "source": digest.hexdigest()[:16] if files else None}


def make_config(config_class: type, config: Any, owner: str) -> Any:
    """Build a config dataclass from ``None``, a mapping of raw values, or an instance.

    Values are typed from the dataclass annotations (see :mod:`vprbench.params`).

    Raises:
        ConfigError: a key is not a field, or a value has the wrong type or is out of range.
    """
    from vprbench.params import build, check

    if config is None:
        return build(config_class, {}, owner)
    if isinstance(config, config_class):
        if dataclasses.is_dataclass(config):
            check(config, owner)
        return config
    if isinstance(config, dict):
        return build(config_class, config, owner)
    raise ConfigError(f"{owner}: config must be a {config_class.__name__} or a dict, got {type(config).__name__}")


def check_descriptors(desc: Any, n_frames: int, method: str) -> np.ndarray:
    """Validate what ``describe`` returned: ``(n_frames, D)`` finite float32.

    Raises:
        MethodError: wrong shape, or NaN/inf values (names the method and how many rows).
    """
    desc = np.asarray(desc)
    if desc.ndim != 2 or desc.shape[0] != n_frames:
        raise MethodError(f"method {method!r}: describe() must return ({n_frames}, D) descriptors, got shape {desc.shape}")
    if desc.shape[1] == 0:
        raise MethodError(f"method {method!r}: describe() returned empty descriptors (shape {desc.shape}, D = 0); "
                          "return at least one value per frame")
    if not (np.issubdtype(desc.dtype, np.floating) or np.issubdtype(desc.dtype, np.integer)
            or desc.dtype == np.bool_):
        raise MethodError(f"method {method!r}: describe() returned {desc.dtype} values; return float32 numbers")
    if np.issubdtype(desc.dtype, np.floating) or np.issubdtype(desc.dtype, np.integer) or desc.dtype == np.bool_:
        with np.errstate(over="ignore"):  # checked just below: 1e300 is inf in float32
            desc = desc.astype(np.float32, copy=False)
    bad = ~np.isfinite(desc).all(axis=1)
    if bad.any():
        raise MethodError(
            f"method {method!r}: describe() returned NaN or inf in {int(bad.sum())} of {n_frames} descriptors "
            f"(first at frame {int(np.flatnonzero(bad)[0])}) as float32; fix the method (e.g. guard divisions by "
            "zero, keep values within float32 range) and rerun"
        )
    return desc

