"""Presets with the MDFL paper's protocol, reading data the user supplies.

* ``nordland`` — spring, summer, fall, winter; 17885 frames per season (12 Hz video); first 16885
  train, last 1000 test; tolerance 10 frames.
  ``protocol=full`` (``--set dataset.protocol=full``) tests every frame of the route after the
  training frames instead of the last 1000 (all of them with ``dataset.train_frames=0``).
* ``gtav`` — sunny, rainy, foggy game footage (Yin et al. 2017); first 9000 train, next 1000 test
  (frames beyond 10000 are ignored); tolerance 10 frames (the paper does not state one).

The root comes from ``root=`` (CLI ``--data-root``), else ``$VPRBENCH_NORDLAND`` / ``$VPRBENCH_GTAV``,
else ``<data root>/<name>`` (``$VPRBENCH_DATA_ROOT``, or the folder ``vprbench datasets download``
installs into). When it is missing, the error says where to put which folders.
"""
from __future__ import annotations

import os
from pathlib import Path
from dataclasses import replace
from typing import Any

from vprbench.errors import DatasetError

from .folder import FolderDataset, list_images

NORDLAND_HELP = (
    "Nordland (NRK 'Nordlandsbanen' recordings, CC BY 3.0; cite Sünderhauf et al. 2013): extract the four "
    "full-length season videos to frames (12 Hz, 17885 frames each, same file names across seasons), e.g. "
    "from the 'Nordland dataset' frame releases linked from the VPR literature"
)
GTAV_HELP = (
    "GTAV weather sequences (Yin et al. 2017, 'condition-directed' multi-domain dataset): one folder per "
    "weather, frames of the same trajectory in file-name order, at least 10000 frames each"
)


def _resolve_root(name: str, env: str, root: Any) -> Path | None:
    if root:
        return Path(str(root)).expanduser()
    if os.environ.get(env):
        return Path(os.environ[env]).expanduser()
    from .downloads.install import data_root

    return data_root() / name  # $VPRBENCH_DATA_ROOT or the download root


def _how(name: str) -> str:
    from .downloads.catalogue import CATALOGUE

    return f" (`vprbench datasets download {name}` says where it comes from)" if name in CATALOGUE else ""


def _preset(name: str, env: str, conditions: list[str], help_text: str, config: Any) -> FolderDataset:
    """Open a protocol preset; ``config`` is a :class:`~vprbench.datasets.configs.NordlandConfig`-like."""
    path = _resolve_root(name, env, config.root)
    layout = ", ".join(f"{c}/" for c in conditions)
    if path is None or not path.is_dir():
        where = f"{path} does not exist" if path is not None else "no data root given"
        raise DatasetError(
            f"dataset {name!r}: {where}. Put the folders {layout} (images in route order) under one folder and "
            f"pass --data-root DIR or set {env}=DIR{_how(name)}. Data: {help_text}"
        )
    missing = [c for c in conditions if not (path / c).is_dir() or not list_images(path / c)]
    if missing:
        raise DatasetError(
            f"dataset {name!r} at {path}: missing image folder(s) {', '.join(missing)}; expected {layout}. Data: {help_text}"
        )
    train_n, test_n = config.train_frames, config.test_frames
    full = getattr(config, "protocol", "paper") == "full"
    if full:  # every frame after the training frames; how many the folders hold decides the test split
        if train_n is None:
            raise DatasetError(f"dataset {name!r}: protocol=full needs a whole number for train_frames (0: test every frame)")
        frames = min(len(list_images(path / c)) for c in (config.conditions or conditions))
        if frames <= train_n:
            raise DatasetError(f"dataset {name!r} at {path}: {frames} frames per condition leave no test frame after "
                               f"train_frames={train_n}; lower --set dataset.train_frames=…")
        test_n = frames - train_n
    if test_n is None or train_n is None:
        raise DatasetError(
            f"dataset {name!r}: the protocol preset needs whole numbers for train_frames and test_frames (got "
            f"{train_n}, {test_n}); give both, or load the folder {path} by path for other splits"
        )
    folder = {k: v for k, v in vars(replace(config, conditions=config.conditions or conditions, name=config.name or name,
                                            test_frames=test_n)).items() if k not in ("root", "protocol")}
    ds = FolderDataset(path, **folder)
    n = min(ds.n_frames(c) for c in ds.conditions)
    if n < train_n + test_n:
        raise DatasetError(f"dataset {name!r} at {path}: {n} frames per condition, the protocol needs {train_n + test_n}")
    if n > train_n + test_n:  # use the first train+test frames, as the paper does for GTAV
        for c in ds.conditions:
            ds.files[c] = ds.files[c][: train_n + test_n]
    what = (f"full route: first {train_n} train, every other frame ({test_n}) test" if full else
            f"MDFL protocol: first {train_n} train, last {test_n} test")
    ds.description = f"{name} ({', '.join(ds.conditions)}), {what}"
    return ds


def nordland(spec: str, config: Any) -> FolderDataset:
    """Nordland four seasons, MDFL protocol (user-supplied data; ``--data-root``)."""
    return _preset("nordland", "VPRBENCH_NORDLAND", ["spring", "summer", "fall", "winter"], NORDLAND_HELP, config)


def gtav(spec: str, config: Any) -> FolderDataset:
    """GTAV sunny/rainy/foggy, MDFL protocol (user-supplied data; ``--data-root``)."""
    return _preset("gtav", "VPRBENCH_GTAV", ["sunny", "rainy", "foggy"], GTAV_HELP, config)
