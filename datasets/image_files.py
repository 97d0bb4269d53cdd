"""Image files to frames: decode (OpenCV), resize to a method's size, colour mode, and the parallel
loader that decodes each file once for every planned size and names a damaged file."""
from __future__ import annotations

import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from vprbench.errors import DatasetError
from vprbench.progress import progress

from .decoding import damaged_frames, decoder_messages, pass_on, problems
from .image_header import check_pixels


def resize_frame(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an ``(H, W, C)`` uint8 image to ``size = (width, height)`` (area filter when shrinking)."""
    w, h = size
    if img.shape[1] == w and img.shape[0] == h:
        return img
    shrink = img.shape[1] > w or img.shape[0] > h
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def to_color_mode(img: np.ndarray, color: str) -> np.ndarray:
    """RGB ``(H, W, 3)`` → ``(H, W, 3)`` for ``"rgb"`` or ``(H, W, 1)`` for ``"gray"``."""
    if color == "gray":
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)[:, :, None]
    return img


def read_image(path: Path) -> np.ndarray:
    """Decode an image file with OpenCV to RGB ``(H, W, 3)`` uint8.

    Raises:
        DatasetError: the file is missing, not a readable image, or larger than
            :data:`~vprbench.datasets.image_header.MAX_IMAGE_PIXELS` by its header (names the file).
    """
    check_pixels(path)  # the header's size before any pixel is decoded
    try:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error as exc:  # OpenCV's own checks (its pixel limit, …) name no file
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise DatasetError(f"image {path} cannot be decoded (OpenCV: {reason}); replace or remove it and rerun") from None
    if img is None:
        reason = "does not exist" if not Path(path).exists() else "is not a readable image (corrupt or unsupported format)"
        raise DatasetError(f"image {path} {reason}; replace or remove it and rerun")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def load_image_files(paths: Sequence[Path], size: tuple[int, int], desc: str | None = None,
                     notes: list[str] | None = None) -> np.ndarray:
    """Decode and resize image files in parallel threads (OpenCV releases the GIL).

    Returns ``(N, H, W, 3)`` RGB uint8 with ``size = (W, H)``. Every image is resized to ``size``
    whatever its aspect ratio. A file the decoder reports as damaged (a truncated JPEG, which OpenCV
    fills with grey) raises :class:`~vprbench.errors.DatasetError` naming it (:mod:`.decoding`).
    Where ``notes`` is a list and the decoded images have more than one original size, a note
    saying so (sizes as ``WxH`` with their counts) is appended to it.
    """
    return load_image_files_sizes(paths, [size], desc, notes)[0]


def load_image_files_sizes(paths: Sequence[Path], sizes: list[tuple[int, int]], desc: str | None = None,
                           notes: list[str] | None = None) -> list[np.ndarray]:
    """:func:`load_image_files` at each of ``sizes`` (``(W, H)``), decoding every file once."""
    originals: list[tuple[int, int]] = [(0, 0)] * len(paths)

    def one(item: tuple[int, Path]) -> list[np.ndarray]:
        i, p = item
        img = read_image(p)
        originals[i] = (img.shape[1], img.shape[0])
        return [resize_frame(img, size) for size in sizes]

    outs = [np.empty((len(paths), size[1], size[0], 3), np.uint8) for size in sizes]
    workers = min(8, os.cpu_count() or 1)
    with decoder_messages() as said:  # libjpeg reports a truncated file on stderr only
        with ThreadPoolExecutor(workers) as pool:
            it = pool.map(one, enumerate(paths))
            for i, imgs in enumerate(progress(it, total=len(paths), desc=desc, unit="img", leave=False,
                                              disable=desc is None or len(paths) < 200)):
                for out, img in zip(outs, imgs):
                    out[i] = img
    if problems(said()):
        found = damaged_frames(paths, read_image)
        if found is not None:
            raise DatasetError(f"image {found[0]} is damaged: the decoder reports {found[1]!r} (it was decoded only in "
                               "part); replace or remove it and rerun")
    pass_on(said())  # benign warnings, or messages no frame repeats when decoded alone
    counts = Counter(originals)
    if notes is not None and len(counts) > 1:
        folders = sorted({str(Path(p).parent) for p in paths})
        where = folders[0] if len(folders) == 1 else f"{folders[0]} (and {len(folders) - 1} more folders)"
        detail = ", ".join(f"{w}x{h}: {n}" for (w, h), n in counts.most_common())
        wanted = ", ".join(f"{w}x{h}" for w, h in sizes)
        note = (f"images in {where} have {len(counts)} different sizes ({detail}); all are resized to the "
                f"method's input size {wanted} whatever their aspect ratio")
        if note not in notes:
            notes.append(note)
    return outs
