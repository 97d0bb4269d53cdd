"""Catalogue datasets as named datasets: ``vprbench run --datasets gardens-point`` opens
``<data root>/gardens-point/`` in its layout, with the parameters its entry sets.

A downloadable dataset is opened only from a folder with a complete download manifest (a folder
an interrupted download left is never taken for the dataset); a dataset got by hand only from a
folder in its layout. Otherwise the error says, in one line, how to get it and where it goes.
The parameters are those of the layout kind (:mod:`vprbench.datasets.configs`) plus ``root``, the
dataset's folder; what the user leaves unset comes from the catalogue entry (e.g. the
VPR_Tutorial folders, ``split=val`` for MSLS), and the dataset is named after the entry.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from vprbench.errors import DatasetError
from vprbench.params import param

from .catalogue import entry as catalogue_entry
from .install import MANIFEST, data_root, read_manifest

_ROOT_DOC = "the dataset's folder (default: <data root>/<name>; the data root is $VPRBENCH_DATA_ROOT or ~/.local/share/vprbench/datasets)"


@dataclass
class TutorialPresetConfig:
    """A VPR_Tutorial dataset of the catalogue (GThard/GTsoft matrices)."""

    root: str | None = param(None, doc=_ROOT_DOC)
    reference: str | None = param(None, doc="the database folder (default: the entry's)")
    conditions: list[str] | None = param(None, doc="the two image folders, database first (default: the entry's)")
    ordered: bool = param(True, doc="frames are in route order: score SeqSLAM too")
    name: str | None = param(None, doc="dataset name in results (default: the preset's name)")


@dataclass
class VprBenchPresetConfig:
    """A VPR-Bench dataset of the catalogue (``query/``, ``ref/``, ``ground_truth_new.npy``)."""

    root: str | None = param(None, doc=_ROOT_DOC)
    name: str | None = param(None, doc="dataset name in results (default: the preset's name)")


@dataclass
class UtmPresetConfig:
    """A VPR-datasets-downloader dataset of the catalogue (``@UTM_east@UTM_north@…`` file names)."""

    root: str | None = param(None, doc=_ROOT_DOC)
    radius: float = param(25.0, gt=0, doc="metres (UTM) within which a database image is a true match")
    split: Literal["test", "val"] | None = param(None, doc="images/<split>/ to evaluate (default: the entry's, test)")
    reference: str | None = param(None, doc="the database folder (default: database, or gallery)")
    conditions: list[str] | None = param(None, doc="query folders to score (default: every queries* folder)")
    ordered: bool = param(False, doc="frames are in route order (by file name): score SeqSLAM too")
    name: str | None = param(None, doc="dataset name in results (default: the preset's name)")


def dataset_folder(name: str, root: str | None = None) -> Path:
    """The folder named dataset ``name`` is read from (``root``, else ``<data root>/<name>``)."""
    return Path(root).expanduser() if root else data_root() / name


def open_preset(spec: str, config: Any) -> Any:
    """Open catalogue dataset ``spec`` with ``config`` (one of the preset configs above).

    Raises:
        DatasetError: not downloaded / not in place (says how to get it), or its layout is broken.
    """
    from vprbench.plugins.dataset_registry import layouts

    entry = catalogue_entry(spec)
    folder = dataset_folder(spec, config.root)
    how = (f"get it with `vprbench datasets download {spec}`" if entry.downloadable
           else f"get it by hand: {entry.manual}")
    where = "" if config.root else f" (or point to it: VPRBENCH_DATA_ROOT=DIR, or --set dataset.{spec}.root=FOLDER)"
    if not folder.is_dir():
        raise DatasetError(f"dataset {spec!r} is not at {folder}: {how}{where}")
    if entry.downloadable and read_manifest(folder) is None:
        raise DatasetError(f"dataset {spec!r} at {folder} has no complete download manifest ({MANIFEST}): an "
                           f"interrupted or foreign download; run `vprbench datasets download {spec} --force`")
    lay = next(lay for lay in layouts() if lay.kind.name == entry.kind)
    kind = lay.kind
    params = {k: v for k, v in vars(config).items() if k != "root"}
    params["name"] = params.get("name") or spec
    for key, value in entry.defaults.items():
        if params.get(key) is None:
            params[key] = value
    if "split" in params and params["split"] is None:
        params["split"] = "test"
    if not lay.recognises(folder):
        raise DatasetError(f"dataset {spec!r}: {folder} is not in the {entry.kind} layout ({kind.layout}); {how}")
    layout_config = kind.resolve("config")(**params)
    dataset = kind.resolve("factory")(str(folder), layout_config)
    dataset.description = f"{spec}: {entry.title}"
    return dataset
