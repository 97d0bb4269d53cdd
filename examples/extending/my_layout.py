"""An extension in one file: a dataset layout (``vprbench run --plugin examples/extending/my_layout.py
--datasets FOLDER ...``).

The layout: a folder holding ``conditions.txt`` (one condition name a line, the reference first)
and ``images/<condition>/`` with each condition's frames in route order. ``recognise`` says
whether a folder is in the layout; ``open`` makes the dataset from it and the layout's typed
parameters (the fields of ``ListedConfig``: ``--set dataset.tolerance=2``). Layouts are tried in
ascending ``priority``: this one (500, the default) after the built-in specific layouts and
before the generic one-sub-folder-per-condition ``folder``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import vprbench
from vprbench.params import param


@dataclass
class ListedConfig:
    """Attributes: ``tolerance`` frames either side that count as the same place; ``name`` in results."""

    tolerance: int = param(1, ge=0, doc="frames either side that count as the same place")
    name: str | None = None


def recognise(path: Path) -> bool:
    """A folder with ``conditions.txt`` and ``images/``."""
    return (Path(path) / "conditions.txt").is_file() and (Path(path) / "images").is_dir()


def open_listed(path: str, config: ListedConfig):
    """The dataset of a ``conditions.txt`` folder: its conditions in the listed order."""
    from vprbench.datasets.folder import FolderDataset

    listed = [line.strip() for line in (Path(path) / "conditions.txt").read_text().splitlines() if line.strip()]
    return FolderDataset(Path(path) / "images", conditions=listed, tolerance=config.tolerance,
                         name=config.name or Path(path).name)


vprbench.register_layout("listed-conditions", recognise=recognise, open=open_listed, config=ListedConfig,
                         doc="conditions.txt (reference first) and images/<condition>/",
                         layout="conditions.txt images/<condition>/")
