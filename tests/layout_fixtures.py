"""Small on-disk fixtures of the dataset layouts people already have (nothing is downloaded).

Every place is a random texture; a condition changes brightness and adds noise, so raw-pixel
methods can tell places apart and a learned method has something to fit.
"""
from pathlib import Path

import cv2
import numpy as np

EAST0, NORTH0 = 500000.0, 4000000.0


def _texture(rng, n, h=24, w=32):
    return rng.integers(0, 255, (n, h, w), dtype=np.uint8)


def _write(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.repeat(img[:, :, None], 3, axis=2))


def _look(place: np.ndarray, rng, k: int) -> np.ndarray:
    return np.clip(place.astype(int) * (1 - 0.15 * k) + rng.normal(0, 12, place.shape), 0, 255).astype(np.uint8)


def utm_name(east: float, north: float, i: int) -> str:
    """``@ UTM_east @ UTM_north @ zone @ letter @ lat @ lon @ pano_id @ tile @ heading @ pitch @ roll @
    height @ timestamp @ note @`` + extension, as VPR-datasets-downloader names its files."""
    return f"@{east:.2f}@{north:.2f}@17@T@36.1@-81.6@pano{i:04d}@@@@@@{1700000000 + i}@@.png"


def utm_layout(root: Path, n_db: int = 20, query_at=None, train: bool = True, seed: int = 0,
               query_folders=("queries",)) -> Path:
    """``images/test/database/`` with ``n_db`` images 10 m apart along the east axis; queries at
    ``query_at`` (east offsets in metres, 4 m north of the line; default one every 20 m + 3 m);
    ``images/train/{database,queries}`` when ``train``."""
    rng = np.random.default_rng(seed)
    places = _texture(rng, n_db * 10 + 40)
    query_at = list(query_at) if query_at is not None else [20.0 * j + 3.0 for j in range(n_db // 2)]
    test = root / "images" / "test"
    for i in range(n_db):
        _write(test / "database" / utm_name(EAST0 + 10.0 * i, NORTH0, i), _look(places[i], rng, 0))
    for k, folder in enumerate(query_folders):
        for j, dx in enumerate(query_at):
            place = places[int(round(dx / 10.0))]
            _write(test / folder / utm_name(EAST0 + dx, NORTH0 + 4.0, 1000 + j), _look(place, rng, 1 + k))
    if train:
        for c, k in (("database", 0), ("queries", 1)):
            for i in range(12):
                _write(root / "images" / "train" / c / utm_name(EAST0 + 5000.0 + 10.0 * i, NORTH0, i),
                       _look(places[n_db + i], rng, k))
    return root


def gt_matrix_layout(root: Path, n: int = 24, seed: int = 0, soft: bool = True, as_npz: bool = True,
                     folders=("100909_0845", "180809_1545")) -> Path:
    """Two traversals of ``n`` places (the tutorial's St Lucia folder names by default), GThard the
    identity and GTsoft ±2 frames (the tutorial builds GardensPoint's this way), as ``GT.npz``."""
    rng = np.random.default_rng(seed)
    places = _texture(rng, n)
    for k, folder in enumerate(folders):
        for i in range(n):
            _write(root / folder / f"image{i:03d}.png", _look(places[i], rng, k))
    hard = np.eye(n, dtype=bool)
    idx = np.arange(n)
    gt_soft = np.abs(idx[:, None] - idx[None, :]) <= 2
    arrays = {"GThard": hard, **({"GTsoft": gt_soft} if soft else {})}
    if as_npz:
        np.savez(root / "GT.npz", **arrays)
    else:
        for k, v in arrays.items():
            np.save(root / f"{k}.npy", v)
    return root
