"""Whole-image passes of a synthetic frame (fog, precipitation, colour grading, noise) at array speed.

A frame is ``(H, W, 3)`` float32 (0..1) plus an ``(H, W)`` float32 depth buffer (m). Every pass
here works in place on buffers of the frame's shape taken from a per-thread pool (:func:`scratch`):
allocating and faulting in fresh megabyte temporaries for every frame cost more than the arithmetic.
Operands are given the image's full shape (:func:`per_channel`, :func:`flat_colour`) because numpy
multiplies same-shape arrays several times faster than a broadcast ``a[..., None]`` — the same
float32 operations in the same order, so the same bits.
"""
from __future__ import annotations

import functools
import threading

import cv2
import numpy as np

from .looks import Look

SHIFT = 4  # sub-pixel bits for cv2 drawing
SCALE = 1 << SHIFT

_POOL = threading.local()


def scratch(name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
    """This thread's reusable buffer ``name`` of ``shape`` (contents undefined until written)."""
    pool = getattr(_POOL, "buffers", None)
    if pool is None:
        pool = _POOL.buffers = {}
    key = (name, tuple(shape), np.dtype(dtype))
    buf = pool.get(key)
    if buf is None:
        buf = pool[key] = np.empty(shape, dtype)
    return buf


def per_channel(a: np.ndarray, name: str = "per_channel") -> np.ndarray:
    """``(H, W)`` float32 → ``(H, W, 3)`` (a scratch buffer ``name``), the value in every channel."""
    return cv2.merge([a, a, a], dst=scratch(name, a.shape + (3,)))


@functools.lru_cache(maxsize=32)
def _flat(colour: tuple, shape: tuple[int, ...]) -> np.ndarray:
    img = np.empty(shape, np.float32)
    img[:] = np.asarray(colour, np.float32)
    img.setflags(write=False)
    return img


def flat_colour(colour, shape: tuple[int, ...]) -> np.ndarray:
    """A read-only (cached) float32 image of ``shape`` ``(..., 3)`` in one colour."""
    return _flat(tuple(float(c) for c in colour), tuple(shape))


def fog(img: np.ndarray, depth: np.ndarray, look: Look) -> None:
    """Blend every pixel of ``img`` towards the fog colour by ``1 - exp(-depth / fog_m)`` (in place)."""
    a = np.multiply(depth, np.float32(-1.0 / look.fog_m), out=scratch("fog.a", depth.shape))
    np.exp(a, out=a)
    np.subtract(1.0, a, out=a)  # sky has depth 0 → a = 0
    d = np.subtract(flat_colour(look.fog, img.shape), img, out=scratch("fog.d", img.shape))
    d *= per_channel(a)
    img += d


def precipitation(img: np.ndarray, look: Look, rng: np.random.Generator) -> None:
    """Rain streaks (slanted light lines) or snowflakes (dots), different in every frame (in place)."""
    if look.rain <= 0 and look.snowfall <= 0:
        return
    layer = precipitation_layer(look, img.shape[:2], rng)
    colour = np.float32(0.85) if look.rain > 0 else np.float32(0.97)
    d = np.subtract(colour, img, out=scratch("precipitation.d", img.shape))
    d *= per_channel(layer)
    img += d


def grade(img: np.ndarray, look: Look, rng: np.random.Generator) -> np.ndarray:
    """Colour grading, blur and sensor noise of ``img``; returns a new ``(H, W, 3)`` uint8 frame."""
    out = cv2.transform(img, grading_matrix(look), dst=scratch("grade", img.shape))
    if look.gamma != 1.0:
        np.clip(out, 0, 1, out=out)
        out **= np.float32(look.gamma)
    if look.blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), look.blur, dst=scratch("grade.blur", img.shape))
    out *= 255.0
    if look.noise > 0:
        out += np.multiply(noise_patch(out.shape, rng), np.float32(look.noise), out=scratch("grade.noise", img.shape))
    out += np.float32(0.5)
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)


@functools.lru_cache(maxsize=64)
def grading_matrix(look: Look) -> np.ndarray:
    """``(3, 4)`` affine colour transform: tint × brightness, then saturation, then contrast about 0.5."""
    luma = np.array([0.299, 0.587, 0.114])
    sat = look.saturation * np.eye(3) + (1 - look.saturation) * np.outer(np.ones(3), luma)
    m = look.contrast * sat @ np.diag(np.asarray(look.tint) * look.brightness)
    return np.concatenate([m, np.full((3, 1), 0.5 * (1 - look.contrast))], 1).astype(np.float32)


_NOISE_BANK: dict[tuple[int, ...], np.ndarray] = {}


def noise_patch(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Unit Gaussian sensor noise of ``shape``: a random crop of a fixed, twice-as-large noise field
    (drawing fresh normals for every frame costs more than the rest of the frame)."""
    h, w = shape[:2]
    bank = _NOISE_BANK.get(shape)
    if bank is None:
        bank = np.random.default_rng(0x401E).standard_normal((2 * h, 2 * w) + tuple(shape[2:]), dtype=np.float32)
        _NOISE_BANK[shape] = bank
    y, x = rng.integers(0, h), rng.integers(0, w)
    return bank[y:y + h, x:x + w]


_PRECIPITATION_BANK: dict[tuple, np.ndarray] = {}
BANK_SIZE = 24


def precipitation_layer(look: Look, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """``(H, W)`` opacity 0..1 of rain streaks / snowflakes: one of :data:`BANK_SIZE` pre-drawn layers,
    shifted cyclically by a random offset (drawing hundreds of anti-aliased strokes per frame is slow)."""
    key = (look.rain, look.snowfall, tuple(shape))
    bank = _PRECIPITATION_BANK.get(key)
    if bank is None:
        bank = np.stack([_draw_precipitation(look, shape, np.random.default_rng([0xA1A, k])) for k in range(BANK_SIZE)])
        _PRECIPITATION_BANK[key] = bank
    k, dx, dy = rng.integers(BANK_SIZE), rng.integers(shape[1]), rng.integers(shape[0])
    b, out = bank[k], scratch("precipitation.layer", tuple(shape))
    h, w = shape  # np.roll(b, (dy, dx), axis=(0, 1)) into the scratch buffer
    out[dy:, dx:], out[dy:, :dx] = b[:h - dy, :w - dx], b[:h - dy, w - dx:]
    out[:dy, dx:], out[:dy, :dx] = b[h - dy:, :w - dx], b[h - dy:, w - dx:]
    return out


def _draw_precipitation(look: Look, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    layer = np.zeros((h, w), np.float32)
    scale = w / 320.0
    for _ in range(look.rain):
        a, b, ln = rng.uniform(0, w), rng.uniform(-20, h), rng.uniform(6, 22) * scale
        sl = 0.18 + 0.05 * rng.standard_normal()
        cv2.line(layer, (int(a * SCALE), int(b * SCALE)), (int((a + sl * ln) * SCALE), int((b + ln) * SCALE)),
                 0.35, 1, cv2.LINE_AA, SHIFT)
    for _ in range(look.snowfall):
        a, b, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0.6, 2.0) * scale
        cv2.circle(layer, (int(a * SCALE), int(b * SCALE)), max(1, int(r * SCALE)), 0.9, -1, cv2.LINE_AA, SHIFT)
    return np.clip(layer, 0, 1)
