"""The degenerate-descriptor check of every describe: the same warnings as the stacked float64
definition it replaced, in memory that does not grow with the route (issue 28: a 27,592-frame
four-condition route peaked at 5.9 GB in the describing worker, 4.5 GB of it this check's copies)."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from vprbench.engine.describing import DISTANCE_SAMPLE, degenerate_warnings
from vprbench.scoring.distances import pairwise_distances


def stacked_definition(descriptors: dict[str, np.ndarray], metric: str) -> list[str]:
    """The check as it was: every condition stacked, copied to float64 (the reference definition)."""
    out: list[str] = []
    stacked = np.concatenate([d for d in descriptors.values() if len(d)])
    if len(stacked) < 2:
        return out

    def constant(x):
        x = x.astype(np.float64)
        return bool(np.all(x.max(axis=0) - x.min(axis=0) <= 1e-6 * max(np.abs(x).max(), 1e-12)))

    n = len(stacked)
    if constant(stacked):
        out.append(f"all {n} identical")
    else:
        same = [c for c, d in descriptors.items() if len(d) >= 2 and constant(d)]
        if same:
            out.append("same " + ",".join(same))
    if not out:
        rows = stacked if n <= DISTANCE_SAMPLE else stacked[np.linspace(0, n - 1, DISTANCE_SAMPLE).astype(np.int64)]
        D = pairwise_distances(rows, rows, metric).astype(np.float64)
        off = D[~np.eye(len(rows), dtype=bool)]
        if off.size and off.max() - off.min() <= 1e-6 * max(1.0, abs(float(off.max()))):
            out.append(f"equal {float(off.max()):.6g}")
    if metric == "cosine":
        zero = int((np.abs(stacked).max(axis=1) == 0).sum())
        if zero:
            out.append(f"{zero} zeros")
    return out


def kinds(warnings: list[str]) -> list[str]:
    """The warning texts reduced to what the reference definition names (kind and count)."""
    out = []
    for w in warnings:
        if w.startswith("all ") and "identical" in w:
            out.append(f"all {w.split()[1]} identical")
        elif w.startswith("every frame of "):
            out.append("same " + w[len("every frame of "):].split(" gets")[0].replace(", ", ","))
        elif w.startswith("every ") and "distance between two descriptors is" in w:
            out.append("equal " + w.split(" is ")[1].split(" ")[0].rstrip(":"))
        elif "all zeros" in w:
            out.append(f"{w.split()[0]} zeros")
    return out


def cases():
    rng = np.random.default_rng(3)
    r = lambda n, d=6: rng.standard_normal((n, d)).astype(np.float32)  # noqa: E731
    zeros = r(40)
    zeros[[3, 17]] = 0
    tiny = np.full((30, 4), 1e-30, np.float32)
    tiny[5, 2] += 1e-36
    yield {"a": r(20), "b": r(30)}, "l2"
    yield {"a": r(20), "b": np.ones((25, 6), np.float32)}, "l1"
    yield {"a": np.ones((20, 6), np.float32), "b": np.ones((25, 6), np.float32)}, "l2"
    yield {"a": np.abs(r(700, 1)) + 1, "b": np.abs(r(900, 1)) + 1}, "cosine"  # 1-D positive: equal cosine distances
    yield {"a": zeros, "b": r(10)}, "cosine"
    yield {"a": tiny, "b": tiny.copy()}, "l2"
    yield {"a": r(600), "b": r(700), "c": r(1), "d": r(0)}, "l2"  # over DISTANCE_SAMPLE rows, an empty condition


@pytest.mark.parametrize("descriptors,metric", list(cases()))
def test_the_same_warnings_as_the_stacked_float64_definition(descriptors, metric):
    assert kinds(degenerate_warnings(descriptors, metric)) == stacked_definition(descriptors, metric)
    assert len(degenerate_warnings(descriptors, metric)) == len(stacked_definition(descriptors, metric))


def _peak(check, descriptors) -> int:
    tracemalloc.start()
    check(descriptors, "cosine")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_memory_does_not_grow_with_the_descriptors():
    """Four conditions of N × 256 float32: what the check allocates beyond the descriptors stays the
    same from N = 4,000 to 16,000 (a block of rows and the 1,024-row distance sample), while the
    stacked float64 definition took several times the descriptors' size."""
    rng = np.random.default_rng(0)
    small = {c: rng.standard_normal((4000, 256), dtype=np.float32) for c in "abcd"}
    large = {c: rng.standard_normal((16000, 256), dtype=np.float32) for c in "abcd"}
    size = sum(d.nbytes for d in large.values())
    assert _peak(degenerate_warnings, large) <= 1.1 * _peak(degenerate_warnings, small) + 2**20
    assert _peak(degenerate_warnings, large) < 0.5 * size
    assert _peak(stacked_definition, large) > 2 * size  # the test sees the copies it forbids
