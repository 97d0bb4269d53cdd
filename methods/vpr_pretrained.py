"""Shared machinery of the pretrained VPR baselines (``netvlad``, ``cosplace``, ``eigenplaces``, ``mixvpr``,
and the DINOv2-era ``salad``, ``boq``, ``megaloc``, ``anyloc``).

Each baseline rebuilds its authors' network module by module, so that the authors' published
weight file loads with ``load_state_dict(strict=True)`` (same keys, same shapes), and describes
frames exactly as the authors' evaluation code does (input normalisation, L2-normalised output).

Weights are found, in order (:func:`locate_weights`):

1. ``weights_file`` (``--set NAME.weights_file=PATH``), which must exist;
2. the place where the authors' own loader caches the file under ``torch.hub.get_dir()``
   (``checkpoints/<file name>`` for ``torch.hub.load_state_dict_from_url``; ``netvlad/…`` for hloc's
   NetVLAD ``.mat``);
3. a download into that place — only for files with a direct URL, and only after a short
   reachability probe (:func:`vprbench.methods.weight_files.url_reachable`), so an offline machine
   fails in seconds. Files published only as Google Drive pages are never downloaded.

Otherwise :class:`~vprbench.errors.MethodUnavailable` is raised with one line naming the file,
where to get it and ``--set NAME.weights_file=PATH``; the runner then reports the method as
``skipped``. Checkpoints are read with ``torch.load(weights_only=True)`` (no code execution);
the numpy scalars that training scripts store beside the weights (best scores, recalls) are the
only extra types allowed.
"""
from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np
import torch
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method import Method
from vprbench.plugins.tensors import batched_inference, frames_to_tensor, resolve_device

from . import weight_files
from .cnn_features import IMAGENET_MEAN, IMAGENET_STD


@dataclass(frozen=True)
class WeightsSource:
    """Where a published weight file comes from and where it is looked for.

    Attributes:
        variant: what the file holds, for messages (e.g. ``"CosPlace ResNet50/2048"``).
        file_name: the published file name.
        url: where to get it: a direct download when ``direct``, else a page (Google Drive).
        cache_path: where the authors' loader keeps it under the torch hub folder.
        direct: whether ``url`` is the file itself (then it is downloaded on first use when online).
        noun: what the file is, in messages (``"weights"``; AnyLoc's ``"vocabulary"``).
    """

    variant: str
    file_name: str
    url: str
    cache_path: Path
    direct: bool = True
    noun: str = "weights"


def hub_dir() -> Path:
    """``torch.hub.get_dir()`` (``$TORCH_HOME/hub``, default ``~/.cache/torch/hub``)."""
    return Path(torch.hub.get_dir())


def locate_weights(owner: str, source: WeightsSource, weights_file: str, field: str = "weights_file") -> Path:
    """The weight file to load: ``weights_file``, else the hub cache, else a download (direct URLs only).

    ``field`` is the config field that overrides the location (named in messages; AnyLoc's vocabulary
    has its own).

    Raises:
        MethodUnavailable: the file is missing and cannot be downloaded here; one line naming the
            file, where to get it and ``--set {owner}.{field}=PATH``.
    """
    cached = source.cache_path
    if weights_file:
        path = Path(weights_file).expanduser()
        if not path.is_file():
            raise MethodUnavailable(
                f"{owner}: {field} {path} does not exist; put {source.file_name} (from {source.url}) there, "
                f"or leave {field} empty to use {cached}"
            )
        return path
    if cached.is_file():
        return cached
    if not source.direct:
        raise MethodUnavailable(
            f"{owner}: {source.variant} {source.noun} {cached} not found; download {source.file_name} from {source.url} "
            f"(Google Drive, no automatic download) to that path, or pass --set {owner}.{field}=PATH"
        )
    if not weight_files.url_reachable(source.url):
        raise MethodUnavailable(
            f"{owner}: {source.variant} {source.noun} {cached} not found and {source.url} cannot be reached (offline?); "
            f"download it to that path (the torch hub folder; TORCH_HOME moves it), or pass --set {owner}.{field}=PATH"
        )
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        torch.hub.download_url_to_file(source.url, str(cached), progress=False)  # temp file, then rename
    except Exception as exc:  # noqa: BLE001 - network or disk failure: unavailable, in one line
        raise MethodUnavailable(
            f"{owner}: downloading {source.url} to {cached} failed ({type(exc).__name__}: {exc}); "
            f"download it by hand to that path, or pass --set {owner}.{field}=PATH"
        ) from None
    return cached


def _numpy_scalar_globals() -> list[Any]:
    """The numpy types a checkpoint's metadata (``best_score``, ``recalls``) may pickle."""
    try:
        from numpy._core import multiarray  # numpy ≥ 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray
    safe: list[Any] = [multiarray.scalar, (multiarray.scalar, "numpy.core.multiarray.scalar"), np.dtype]
    safe += [getattr(np.dtypes, n) for n in dir(np.dtypes) if n.endswith("DType")]
    return safe


def read_checkpoint(path: Path, owner: str) -> Any:
    """``torch.load(path, weights_only=True)``; numpy scalars beside the weights are allowed.

    Raises:
        MethodUnavailable: the file cannot be read (damaged, truncated, or not a torch file).
    """
    mmap = zipfile.is_zipfile(path)  # files from torch < 1.6 use the legacy format, which cannot be mmapped
    try:
        try:
            return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
        except pickle.UnpicklingError:
            with torch.serialization.safe_globals(_numpy_scalar_globals()):
                return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # noqa: BLE001
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise MethodUnavailable(
            f"{owner}: cannot read weights file {path} ({type(exc).__name__}: {first[:200]}); "
            "delete it and download it again"
        ) from None


def extract_state_dict(obj: Any, owner: str, path: Path) -> dict[str, torch.Tensor]:
    """The state dict inside a checkpoint: the object itself, or its ``"state_dict"`` entry
    (training checkpoints of pytorch-NetVlad, Patch-NetVLAD and Lightning). ``module.`` parts
    that ``nn.DataParallel`` adds to key names are dropped.

    Raises:
        MethodError: the file holds no state dict.
    """
    if isinstance(obj, Mapping) and isinstance(obj.get("state_dict"), Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise MethodError(f"{owner}: {path} holds no state dict (a mapping of names to tensors); "
                          "use the published weight file")
    return {".".join(p for p in k.split(".") if p != "module"): v for k, v in obj.items()}


def load_strict(model: nn.Module, state: Mapping[str, torch.Tensor], owner: str, path: Path,
                source: WeightsSource) -> None:
    """``model.load_state_dict(state, strict=True, assign=True)`` with a one-line error.

    ``assign=True`` lets ``model`` be built on the ``meta`` device (no wasted initialisation);
    floating tensors are converted to float32.

    Raises:
        MethodError: keys or shapes differ; names the first differences and the file to use.
    """
    wanted = model.state_dict()
    missing = [k for k in wanted if k not in state]
    unexpected = [k for k in state if k not in wanted]
    shapes = [f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in wanted.items()
              if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing {', '.join(missing[:3])}{' …' if len(missing) > 3 else ''} ({len(missing)})")
        if unexpected:
            parts.append(f"unexpected {', '.join(unexpected[:3])}{' …' if len(unexpected) > 3 else ''} ({len(unexpected)})")
        if shapes:
            parts.append(f"shape (file vs model) {'; '.join(shapes[:2])}{' …' if len(shapes) > 2 else ''}")
        raise MethodError(
            f"{owner}: {path} does not fit {source.variant}: {'; '.join(parts)}; "
            f"use {source.file_name} (from {source.url}) or set the matching variant"
        )
    converted = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    model.load_state_dict(converted, strict=True, assign=True)


def l2_normalize(x: torch.Tensor, dim: int = 1) -> torch.Tensor:
    """``x / max(‖x‖₂, 1e-12)`` along ``dim`` (``F.normalize``)."""
    return nn.functional.normalize(x, p=2.0, dim=dim)


class PretrainedVPRMethod(Method):
    """Base of the pretrained VPR baselines: lazy strict loading, batched ``channels_last`` inference.

    Subclasses set ``config_class`` (a dataclass with at least ``weights_file`` and ``batch_size``;
    ``width``/``height`` where the input size is free) and implement :meth:`weights_source`
    (per config) and :meth:`build_model` (the authors' module tree; it is built on the ``meta``
    device and receives the file's tensors). :meth:`state_from_file` may convert a file that is
    not a torch state dict (NetVLAD's MATLAB ``.mat``).

    Metric: ``l2``. Every baseline L2-normalises its descriptors and its authors rank by
    Euclidean distance (faiss ``IndexFlatL2``); on unit vectors that ranking equals cosine's.
    """

    metric = "l2"
    color = "rgb"
    #: Input normalisation in [0, 1] units (``frames_to_tensor``); the authors' ImageNet mean/std.
    mean: tuple[float, ...] = IMAGENET_MEAN
    std: tuple[float, ...] = IMAGENET_STD
    #: Smallest input side (px) the network accepts.
    min_side: ClassVar[int] = 32
    #: ``(width, height)`` the network requires (its aggregator has fixed sizes), or ``None``.
    fixed_input: ClassVar[tuple[int, int] | None] = None

    def __init__(self, config: Any = None, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        if c.batch_size < 1:
            raise ConfigError(f"{self.name}.batch_size must be ≥ 1, got {c.batch_size}")
        if self.fixed_input is None and min(self.input_size) < self.min_side:
            w, h = self.input_size
            raise ConfigError(f"{self.name}: input {w}×{h} is too small; width and height must be "
                              f"≥ {self.min_side} px")
        self.check_variant()
        self._model: nn.Module | None = None

    # --------------------------------------------------------------------------------- subclass
    def check_variant(self) -> None:
        """Raise :class:`ConfigError` (one line, naming the published choices) for an unpublished variant."""

    def weights_source(self) -> WeightsSource:
        """The published file of the configured variant."""
        raise NotImplementedError

    def build_model(self) -> nn.Module:
        """The network (``(B, 3, H, W)`` normalised → ``(B, D)``), keys and shapes as the published file."""
        raise NotImplementedError

    def state_from_file(self, path: Path) -> dict[str, torch.Tensor]:
        """The state dict in ``path`` (default: a torch checkpoint, see :func:`extract_state_dict`)."""
        return extract_state_dict(read_checkpoint(path, self.name), self.name, path)

    # ---------------------------------------------------------------------------------- contract
    @property
    def input_size(self) -> tuple[int, int]:
        return self.fixed_input or (self.config.width, self.config.height)

    @classmethod
    def availability(cls) -> str | None:
        """``None`` when the default variant's file is in the torch hub folder, else why not (no network).

        A configured ``weights_file`` or another variant is not known here; :meth:`prepare` is the
        authoritative check.
        """
        source = cls().weights_source()
        if source.cache_path.is_file():
            return None
        if source.direct:
            return (f"{source.variant} {source.noun} {source.cache_path} not found: downloaded on first use when "
                    f"online; offline, put the file there or pass --set {cls.name}.weights_file=PATH")
        return (f"{source.variant} {source.noun} {source.cache_path} not found: download {source.file_name} from "
                f"{source.url} (Google Drive) to that path, or pass --set {cls.name}.weights_file=PATH")

    def fingerprint(self, **kwargs: Any) -> str:
        """Config, code and, for an explicit ``weights_file``, that file's size and mtime: another file at
        the same path keys new descriptor caches. (Files in the hub folder carry the published name.)"""
        import hashlib

        base = super().fingerprint(**kwargs)
        path = Path(self.config.weights_file).expanduser() if self.config.weights_file else None
        if path is None or not path.is_file():
            return base
        st = path.stat()
        return hashlib.sha256(f"{base}/weights={st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:16]

    def prepare(self) -> nn.Module:
        """Find and strictly load the weights once; eval mode, no gradients, ``channels_last``, on ``device``.

        Raises:
            MethodUnavailable: the weight file is missing (see :func:`locate_weights`) or unreadable.
            MethodError: the file does not have the published keys and shapes.
        """
        if self._model is None:
            source = self.weights_source()
            path = locate_weights(self.name, source, self.config.weights_file)
            state = self.state_from_file(path)
            with torch.device("meta"):
                model = self.build_model()
            load_strict(model, state, self.name, path, source)
            model.eval()
            for p in model.parameters():
                p.requires_grad_(False)
            self._model = model.to(resolve_device(self.device), memory_format=torch.channels_last)
        return self._model

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """Describe ``(N, H, W, 3)`` uint8 RGB frames at :attr:`input_size`.

        Returns:
            ``(N, D)`` float32, L2-normalised rows.
        """
        w, h = self.input_size
        if frames.ndim != 4 or frames.shape[1:] != (h, w, 3) or frames.dtype != np.uint8:
            raise MethodError(
                f"{self.name}: describe() expects (N, {h}, {w}, 3) uint8 RGB frames, got {frames.shape} {frames.dtype}; "
                f"resize frames to the method's input_size {w}×{h}"
            )
        model = self.prepare()  # sets mean/std where the file defines them (NetVLAD's MATLAB average image)
        to_tensor = partial(frames_to_tensor, device=resolve_device(self.device), mean=self.mean, std=self.std,
                            channels_last=True)
        return batched_inference(model, frames, batch_size=self.config.batch_size, to_tensor=to_tensor,
                                 desc=f"{self.name} describe")
