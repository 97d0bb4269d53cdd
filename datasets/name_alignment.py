"""Index-aligned ground truth checked against the frame numbers in the file names.

Index-aligned ground truth pairs frame ``i`` of one condition with frame ``i`` of another. Where
the names carry an index or a timestamp (``image0001.png``, ``0001.jpg``, ``images-00010.png``,
``1700000000.25.png``), a copy that lost files — or two folders that each lack different frames —
keeps equal counts while every frame after the gap is paired with the wrong place. Each name's
*frame number* (the last number of its stem, decimals read as decimals; the first number, or all
of them, where the last is not unique within a folder) is compared position by position: where two
conditions share frame numbers at all, they must agree at every position. Conditions whose numbers
never meet (timestamps of two different days) are numbered independently and cannot be checked;
the run log says so, as it does for names without numbers.
"""
from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path
from typing import Callable

from vprbench.errors import DatasetError

_NUMBER = re.compile(r"\d+(?:\.\d+)?")

#: How ``check_names=false`` is spelled on the command line (the escape hatch in every message).
IGNORE_HINT = "--set dataset.check_names=false"


def _numbers(stem: str) -> list[Decimal]:
    from .folder import _protect_dots  # a dot between two numbers of a dotted chain is no decimal point

    return [Decimal(t) for t in _NUMBER.findall(_protect_dots(stem))]


_KEYS: tuple[Callable[[list[Decimal]], object], ...] = (lambda n: n[-1], lambda n: n[0], tuple)


def _pair_keys(a: list[Path], b: list[Path]) -> tuple[list, list] | None:
    """Frame numbers of two folders (``Decimal``, or tuples of them) by the first rule of the module
    docstring that gives every file of each folder its own; ``None`` where a name has no digit or
    no rule makes them unique."""
    na, nb = ([_numbers(Path(p).stem) for p in f] for f in (a, b))
    if not all(na) or not all(nb):
        return None
    for key in _KEYS:
        ka, kb = [key(n) for n in na], [key(n) for n in nb]
        if len(set(ka)) == len(ka) and len(set(kb)) == len(kb):
            return ka, kb
    return None


def check_aligned_names(name: str, files: dict[str, list[Path]], notes: list[str]) -> None:
    """Refuse index-aligned traversals whose file names say the frames are shifted.

    ``files`` maps each condition to its image paths in frame order (the first condition is the
    reference; every list has the same length). Each other condition is compared with the
    reference; a pair that cannot be checked gets a note in ``notes``.

    Raises:
        DatasetError: the two conditions share frame numbers, but not at the same positions (names
            the first such position, both file names and where the reference's name sits instead).
    """
    conditions = list(files)
    ref = conditions[0]
    for other in conditions[1:]:
        a, b = files[ref], files[other]
        keys = _pair_keys(a, b)
        if keys is None:
            notes.append(f"index-aligned ground truth of {ref} and {other} is not checked against the file names: "
                         "not every name carries its own frame number; check that frame i of each folder is the "
                         "same place")
            continue
        ka, kb = keys
        if not set(ka) & set(kb):
            notes.append(f"index-aligned ground truth of {ref} and {other} is not checked against the file names: "
                         f"their frame numbers never meet (e.g. {a[0].name}, {b[0].name}: numbered independently, "
                         "such as timestamps); check that frame i of each folder is the same place")
            continue
        i = next((i for i, (x, y) in enumerate(zip(ka, kb)) if x != y), None)
        if i is None:
            continue
        where = {k: j for j, k in enumerate(kb)}.get(ka[i])
        shifted = (f"{a[i].name}'s number is frame {where} of {other}" if where is not None else
                   f"{other} has no frame numbered like {a[i].name}")
        raise DatasetError(
            f"dataset {name!r}: index-aligned ground truth pairs frame {i} of {ref} ({a[i].name}) with frame {i} of "
            f"{other} ({b[i].name}), whose names carry different frame numbers ({shifted}); "
            f"{name_differences({ref: a, other: b})} — give every condition folder the same frames (a copy that "
            f"lost files?), add positions.csv (x,y in metres) to every condition folder, or, if frame i is the same "
            f"place in every folder whatever the names, pass {IGNORE_HINT}")


def name_differences(files: dict[str, list[Path]], shown: int = 3) -> str:
    """Which file names (compared without extension) are not in every condition folder."""
    from .folder import natural_key

    stems = {c: {p.stem: p.name for p in f} for c, f in files.items()}
    common = set.intersection(*(set(s) for s in stems.values()))
    if not common:
        return "the folders share no file names, so they cannot be compared by name"
    parts = []
    for c, by_stem in stems.items():
        extra = [by_stem[s] for s in sorted(set(by_stem) - common, key=lambda n: natural_key(Path(n)))]
        if extra:
            more = f", … ({len(extra) - shown} more)" if len(extra) > shown else ""
            label = f"only in {c}" if len(stems) == 2 else f"in {c} but not in every folder"
            parts.append(f"{label} ({len(extra)}): {', '.join(extra[:shown])}{more}")
    return "; ".join(parts) or "the file names differ only in extension"


def note_text_order(files: dict[str, list[Path]], gt_file: str, notes: list[str]) -> None:
    """For ground truth that counts images by their place in a folder (``ground_truth_new.npy``,
    ``GThard``): note each folder whose natural order (``img2`` before ``img10``, what vprbench uses)
    differs from plain text order (``img10`` before ``img2``), as a tool that made the file may have
    counted in either."""
    for c, paths in files.items():
        text = sorted(paths, key=lambda p: p.name)
        if text != list(paths):
            i = next(i for i, (a, b) in enumerate(zip(paths, text)) if a != b)
            notes.append(f"{gt_file} counts the images of {c}/ by their place in the folder: vprbench puts them in "
                         f"natural order (image {i} is {paths[i].name}), plain text order would put {text[i].name} "
                         f"there; check that {gt_file} was made in natural order (zero-padded names avoid the doubt)")
