"""Describe a dataset's test frames with a method, cached on disk; time ``describe`` in every run.

Cache: ``<cache>/descriptors/<dataset>-<dataset fp>/<method>-<method fp>[-<checkpoint>][-<device>]/<condition>.npy``
(the device only for methods whose descriptors can depend on it). A cached entry is used only if
it has one finite row per test frame; anything else is described again.

Timings are never read from the cache: a descriptor cache carries no measurement. When every
condition comes from the cache, ``describe`` is timed on a sample of the test frames in this run,
on this run's device and thread count, and the sample size is recorded beside the figure.
"""
from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vprbench.store.cache import cache_root, cache_writable, fingerprint, load_array, save_array
from vprbench.store.atomic import locked
from vprbench.store.path_names import cache_component
from vprbench.plugins.method import Method, check_descriptors

#: Frames timed when every descriptor came from the cache (at least one batch).
TIMING_SAMPLE = 64


@dataclass
class Described:
    """Descriptors of every condition's test frames, and how ``describe`` was timed in this run.

    Attributes:
        descriptors: condition → ``(N, D)`` float32.
        seconds: wall time of the timed ``describe`` calls.
        timed_frames: frames those calls described (all frames described now, or a sample).
        n_frames: test frames over all conditions.
        from_cache: conditions whose descriptors were read from the cache.
        files: condition → its descriptor file in the cache (read or written now; none uncached).
    """

    descriptors: dict[str, np.ndarray]
    seconds: float
    timed_frames: int
    n_frames: int
    from_cache: list[str] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def ms_per_image(self) -> float:
        return 1000.0 * self.seconds / self.timed_frames if self.timed_frames else float("nan")


def descriptor_dir(method: Method, dataset, checkpoint_tag: str = "", *, raw: bool = False) -> Path:
    """The cache folder of a unit's descriptors; ``raw``: of the method's own descriptors, before
    the engine removes the condition from them (the same folder where it removes nothing)."""
    tag = f"-{checkpoint_tag}" if checkpoint_tag else ""
    if method.device_dependent:  # torch version, threads and device can change the float results
        tag += f"-{fingerprint(method.runtime_identity(), 8)}"
    fp = method.fingerprint(exclude=("remove_condition",)) if raw else method.fingerprint()
    return (cache_root() / "descriptors" / f"{cache_component(dataset.name)}-{dataset.fingerprint()}"
            / f"{cache_component(method.name)}-{fp}{tag}")


def entry_lock(folder: Path):
    """The lock of one cache entry (two runs making the same entry take turns: the second waits and
    reads what the first wrote); none where the cache is not writable."""
    return locked(folder) if cache_writable() else nullcontext()


def _inputs(method: Method, dataset, condition: str, limit: int | None = None):
    """What ``describe`` takes: the test frames, or their names for methods that look descriptors
    up by name (``reads_frames = False``: no frame is decoded or rendered).

    Frames are the method's own copy: the dataset's frames are shared by every method of the run
    and by the frame cache, and a method that changes its input in place (``frames -= mean``, a
    ``torch.from_numpy`` view written to) must not change what the next method sees."""
    if method.reads_frames:
        return dataset.frames(condition, "test", method.input_size, method.color)[:limit].copy()
    return dataset.image_names(condition, "test")[:limit]


def _timed_describe(method: Method, frames) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    desc = method.describe(frames) if method.reads_frames else method.describe_images(list(frames))
    return desc, time.perf_counter() - t0


def cached_rows(method: Method, folder: Path, rows: dict[str, int], inputs) -> Described:
    """Descriptors of each condition of ``rows`` (condition → number of frames), read from
    ``folder/<condition>.npy`` where that holds one finite row per frame, else described now from
    ``inputs(condition)`` (frames or image names), validated and written there; the test and the
    training descriptor stages both go through here (docs/architecture.md invariant 1)."""
    out = Described({}, 0.0, 0, 0)
    for c, n in rows.items():
        path = folder / f"{cache_component(c)}.npy"
        entry = load_array(path, rows=n, dtype=np.float32, finite=True)
        if entry is not None and entry.ndim == 2 and entry.shape[1] > 0:
            out.descriptors[c], out.files[c] = entry, path
            out.from_cache.append(c)
        else:
            frames = inputs(c)
            desc, dt = _timed_describe(method, frames)
            out.descriptors[c] = check_descriptors(desc, len(frames), method.name)
            out.seconds += dt
            out.timed_frames += len(frames)
            if save_array(path, out.descriptors[c]):
                out.files[c] = path
        out.n_frames += len(out.descriptors[c])
    return out


def describe_dataset(method: Method, dataset, *, checkpoint_tag: str = "") -> Described:
    """The method's own descriptors of every condition's test frames (validated: finite, ``(N, D)``,
    D > 0), before any ``remove_condition`` (:mod:`vprbench.engine.condition_stage`), in the
    folder ``descriptor_dir(…, raw=True)``: never in a removal's (:func:`cached_rows`, under the
    entry's lock).
    """
    folder = descriptor_dir(method, dataset, checkpoint_tag, raw=True)
    with entry_lock(folder):
        out = cached_rows(method, folder, {c: len(dataset.indices(c, "test")) for c in dataset.conditions},
                          lambda c: _inputs(method, dataset, c))
    if out.timed_frames == 0 and out.descriptors:
        # Everything came from the cache: measure describe() on a sample now, never reuse a timing.
        sample = _inputs(method, dataset, dataset.conditions[0], limit=max(TIMING_SAMPLE, method.batch_size))
        out.seconds, out.timed_frames = _timed_describe(method, sample)[1], len(sample)
    return out


def degenerate_warnings(descriptors: dict[str, np.ndarray], metric: str) -> list[str]:
    """Why these descriptors cannot tell places apart, if they cannot (empty list otherwise).

    Flags descriptors that are the same for every frame (all rows equal, or no dimension varying
    across frames beyond float32 round-off), a condition whose frames all get one descriptor,
    descriptors whose pairwise distances under ``metric`` are all equal (e.g. ``(N, 1)`` positive
    values under cosine: every distance is 0), and all-zero rows under the cosine metric (their
    angle is undefined).

    Memory: a few ``(D,)`` vectors and one block of :data:`ROW_BLOCK` rows beyond the descriptors
    themselves — the conditions are never stacked into one array, nor copied to float64 (four
    27,592-frame conditions of 2048-D took 4.5 GB of copies here before).
    """
    warnings: list[str] = []
    arrays = [d for d in descriptors.values() if len(d)]
    n = sum(len(d) for d in arrays)
    if n < 2:
        return warnings
    # Column minima and maxima are exact in float32, so these are the bytes of the stacked float64 check.
    ranges = {c: _column_range(d) for c, d in descriptors.items() if len(d)}
    lo = np.min([r[0] for r in ranges.values()], axis=0)
    hi = np.max([r[1] for r in ranges.values()], axis=0)
    if _constant(lo, hi):
        warnings.append(f"all {n} descriptors are identical (no dimension varies across frames): "
                        "the method cannot tell places apart and its AUC is meaningless; check that it sees "
                        "the frames it expects (colour mode, input size)")
    else:
        same = [c for c, d in descriptors.items() if len(d) >= 2 and _constant(*ranges[c])]
        if same:
            warnings.append(f"every frame of {', '.join(same)} gets the same descriptor: the method cannot "
                            "tell places apart there")
    if not warnings:
        spread = _equal_distances(arrays, n, metric)
        if spread is not None:
            warnings.append(spread)
    if metric == "cosine":
        zero = sum(int((np.abs(d[i:i + ROW_BLOCK]).max(axis=1) == 0).sum())
                   for d in arrays for i in range(0, len(d), ROW_BLOCK))
        if zero:
            warnings.append(f"{zero} of {n} descriptors are all zeros: their cosine distance to "
                            "everything is 1, so they match nothing")
    return warnings


#: Rows of a descriptor matrix taken at a time by the checks above (bounds their temporaries).
ROW_BLOCK = 4096


def _column_range(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(D,)`` column minima and maxima of ``(N, D)`` descriptors, as float64."""
    return d.min(axis=0).astype(np.float64), d.max(axis=0).astype(np.float64)


def _constant(lo: np.ndarray, hi: np.ndarray) -> bool:
    """No column varies beyond float32 round-off of the largest magnitude."""
    scale = float(max(np.abs(lo).max(), np.abs(hi).max())) if lo.size else 0.0
    return bool(np.all(hi - lo <= 1e-6 * max(scale, 1e-12)))


#: Descriptors compared pairwise by :func:`_equal_distances` (evenly spaced over all frames).
DISTANCE_SAMPLE = 1024


def _equal_distances(arrays: list[np.ndarray], n: int, metric: str) -> str | None:
    """A warning if every pairwise ``metric`` distance between distinct descriptors is the same
    (within float32 round-off), measured on up to :data:`DISTANCE_SAMPLE` evenly spaced rows of
    the conditions' descriptors taken in order (``n`` rows in all)."""
    from vprbench.scoring.distances import pairwise_distances

    starts = np.cumsum([0] + [len(d) for d in arrays])
    picks = np.arange(n) if n <= DISTANCE_SAMPLE else np.linspace(0, n - 1, DISTANCE_SAMPLE).astype(np.int64)
    which = np.searchsorted(starts, picks, side="right") - 1
    rows = np.stack([arrays[w][i - starts[w]] for w, i in zip(which, picks)])
    D = pairwise_distances(rows, rows, metric).astype(np.float64)
    off = D[~np.eye(len(rows), dtype=bool)]
    if off.size == 0 or off.max() - off.min() > 1e-6 * max(1.0, abs(float(off.max()))):
        return None
    sampled = "" if len(rows) == n else f" (checked on {len(rows)} of {n} descriptors, evenly spaced)"
    return (f"every {metric} distance between two descriptors is {float(off.max()):.6g}{sampled}: the "
            "descriptors cannot tell places apart and the AUC is meaningless; check the descriptor size "
            "and the metric (e.g. a 1-D descriptor under cosine distance has one direction)")
