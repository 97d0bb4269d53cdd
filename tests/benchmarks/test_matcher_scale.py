"""SeqSLAM over full routes in bounded memory (``vprbench.scoring.seqslam_tiled``) and exact k-NN at scale.

Run: ``pytest tests/benchmarks/test_matcher_scale.py --benchmark-enable -s`` (the 30000² case takes
minutes and runs only with ``--benchmark-enable``). Without it every test is a smoke test on a
small size. Figures (``extra_info`` and the printed lines), not timed assertions:

- SeqSLAM, OpenSeqSLAM defaults, from synthetic 64-dim descriptors (l2) at 2000², 10000², 30000²:
  seconds, ns per matrix cell, and peak extra memory, measured two ways: the process's peak RSS
  (``VmHWM`` after resetting it through ``/proc/self/clear_refs``, minus ``VmRSS`` before: every
  allocation, torch's included) and ``tracemalloc``'s peak (NumPy allocations only).
- The tiled search against the dense one at 2000²: identical matches, the ratio of times.
- The physical limit: the search does ``N_ref × N_query × n_speeds × (ds+1)`` additions; achieved
  additions per second beside a fused add (``np.add(a, b, out=a)`` on float32 arrays the size of
  one search block, repeated until it has done as many additions).
"""
import os
import resource
import time
import tracemalloc

import numpy as np
import pytest
import torch

from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.knn import faiss_available, nearest
from vprbench.scoring.matching import SeqSLAMConfig, contrast_enhance, seqslam, sequence_search, top_k
from seqslam_from_matrix import seqslam_from_matrix

from vprbench.scoring.seqslam_tiled import seqslam_from_descriptors, sequence_search_torch

SMOKE = {2000: 300, 10000: 500, 30000: None}  # benchmark size → size when benchmarks are disabled


def route(n, dim=64, seed=0):
    """Random places seen twice with noise: D has a low-cost diagonal."""
    rng = np.random.default_rng(seed)
    places = rng.standard_normal((n, dim), dtype=np.float32)
    return (places + 0.5 * rng.standard_normal((n, dim), dtype=np.float32),
            places + 0.5 * rng.standard_normal((n, dim), dtype=np.float32))


def size(benchmark, n):
    if not benchmark.disabled:
        return n
    if SMOKE[n] is None:
        pytest.skip(f"{n}² takes minutes: runs only with --benchmark-enable")
    return SMOKE[n]


def _status_kib(field):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def measure(fn):
    """``(result, seconds, peak extra RSS bytes, tracemalloc peak bytes, how RSS was measured)``."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # resets VmHWM to the current RSS
        how = "VmHWM reset via /proc/self/clear_refs"
    except OSError:
        how = "ru_maxrss since process start (not reset: an upper bound)"
    try:
        before = _status_kib("VmRSS") * 1024
    except (OSError, KeyError):
        before, how = 0, "unavailable"
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        result = fn()
        seconds = time.perf_counter() - t0
        traced = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    if how.startswith("VmHWM"):
        rss = _status_kib("VmHWM") * 1024 - before
    else:
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before
    return result, seconds, rss, traced, how


def additions(n_ref, n_query, config):
    return n_ref * n_query * len(config.moves()) * (config.even_ds + 1)


def fused_add_rate(shape, total, backend="numpy"):
    """Additions per second of a repeated in-place add on float32 arrays of ``shape``."""
    if backend == "numpy":
        a, b = np.ones(shape, np.float32), np.ones(shape, np.float32)
        add = lambda: np.add(a, b, out=a)  # noqa: E731
    else:
        a, b = torch.ones(shape), torch.ones(shape)
        add = lambda: torch.add(a, b, out=a)  # noqa: E731
    reps = max(1, int(total // int(np.prod(shape))))
    best = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        for _ in range(reps):
            add()
        best = min(best, time.perf_counter() - t0)
    return reps * int(np.prod(shape)) / best


@pytest.mark.parametrize("n", [2000, 10000, 30000])
def test_seqslam_tiled_scale(benchmark, n):
    n = size(benchmark, n)
    ref, query = route(n)
    config = SeqSLAMConfig()
    load_before = os.getloadavg()
    info, out = {}, {}

    def run():
        info.clear()
        out["m"] = measure(lambda: seqslam_from_descriptors(ref, query, "l2", config, info=info))
        return out["m"][0]

    result = benchmark.pedantic(run, rounds=3 if n <= 2000 else 1, iterations=1)
    _, seconds, rss, traced, how = out["m"]
    scored = result.scored
    assert (np.abs(result.best_ref[scored] - np.nonzero(scored)[0]) <= 1).mean() > 0.99  # the diagonal
    adds = additions(n, n, config)
    figures = {
        "n_ref": n, "n_query": n, "seconds": round(seconds, 3), "ns_per_cell": round(seconds / n / n * 1e9, 2),
        "peak_extra_rss_mb": round(rss / 2**20, 1), "tracemalloc_peak_mb": round(traced / 2**20, 1),
        "estimated_mb": round(info["estimated_bytes"] / 2**20, 1), "dense_float32_matrix_mb": round(4 * n * n / 2**20, 1),
        "chunk": info["chunk"], "recomputed_chunks": info["recomputed_chunks"],
        "phases_s": {k: round(v, 2) for k, v in info["seconds"].items()},
        "additions_per_s_total": f"{adds / seconds:.3g}", "additions_per_s_search": f"{adds / info['seconds']['search']:.3g}",
        "rss_measured_by": how, "torch_threads": torch.get_num_threads(),
        "loadavg_before_after": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
    }
    benchmark.extra_info.update(figures)
    print(f"\nSeqSLAM tiled {n}²: {figures}")


def test_tiled_against_dense_2000(benchmark):
    n = size(benchmark, 2000)
    ref, query = route(n, seed=1)
    config = SeqSLAMConfig()

    def dense():
        return seqslam(pairwise_distances(ref, query, "l2"), config)

    timings = {}
    for name, fn in (("dense", dense), ("tiled_keep1", lambda: seqslam_from_descriptors(ref, query, "l2", config, chunk=1024))):
        fn()  # warm-up
        runs = [measure(fn) for _ in range(3)]
        timings[name] = (runs[0][0], min(r[1] for r in runs), max(r[3] for r in runs))
    tiled = benchmark.pedantic(seqslam_from_descriptors, args=(ref, query, "l2", config), rounds=3, iterations=1)
    want = timings["dense"][0]
    for got in (tiled, timings["tiled_keep1"][0]):
        np.testing.assert_array_equal(got.best_ref, want.best_ref)
        np.testing.assert_array_equal(got.confidence, want.confidence)
    D = pairwise_distances(ref, query, "l2")
    t_dense_m = min(measure(lambda: seqslam(D, config))[1] for _ in range(3))
    t_tiled_m = min(measure(lambda: seqslam_from_matrix(D, config, keep=0))[1] for _ in range(3))
    if benchmark.stats is None:
        return
    t_tiled = benchmark.stats.stats.min
    figures = {
        "dense_s": round(timings["dense"][1], 3), "tiled_s": round(t_tiled, 3),
        "tiled_over_dense": round(t_tiled / timings["dense"][1], 2),
        "tiled_recompute_all_s": round(timings["tiled_keep1"][1], 3),
        "tiled_recompute_all_over_dense": round(timings["tiled_keep1"][1] / timings["dense"][1], 2),
        "on_a_given_D_dense_s": round(t_dense_m, 3), "on_a_given_D_tiled_two_passes_s": round(t_tiled_m, 3),
        "dense_tracemalloc_peak_mb": round(timings["dense"][2] / 2**20, 1),
        "tiled_recompute_all_tracemalloc_peak_mb": round(timings["tiled_keep1"][2] / 2**20, 1),
        "loadavg": round(os.getloadavg()[0], 2),
    }
    benchmark.extra_info.update(figures)
    print(f"\ntiled vs dense {n}²: {figures}")


def test_search_against_the_add_limit(benchmark):
    n = size(benchmark, 2000)
    ref, query = route(n, seed=2)
    config = SeqSLAMConfig()
    D = pairwise_distances(ref, query, "l2")
    DD = contrast_enhance(D, config.contrast_window, pad_rows=int(config.moves().max()) + 1)
    result = benchmark.pedantic(sequence_search, args=(DD, n, config), rounds=3, iterations=1)
    assert result.scored.sum() == n - config.even_ds
    if benchmark.stats is None:
        return
    adds = additions(n, n, config)
    search = adds / benchmark.stats.stats.min
    DD_t = torch.from_numpy(DD)
    sequence_search_torch(DD_t, n, config)  # warm-up
    t_torch = min(measure(lambda: sequence_search_torch(DD_t, n, config))[1] for _ in range(3))
    block = (n + 1, config.block_size)  # the search's accumulator
    peaks = {"numpy_block": fused_add_rate(block, adds), "numpy_in_cache_64x256": fused_add_rate((64, 256), adds),
             f"torch_block_{torch.get_num_threads()}_threads": fused_add_rate(block, adds, "torch")}
    figures = {"additions": f"{adds:.3g}", "search_additions_per_s": f"{search:.3g}",
               f"torch_cpu_search_{torch.get_num_threads()}_threads_additions_per_s": f"{adds / t_torch:.3g}",
               **{f"peak_{k}_per_s": f"{v:.3g}" for k, v in peaks.items()},
               **{f"gap_to_{k}": round(v / search, 2) for k, v in peaks.items()},
               "loadavg": round(os.getloadavg()[0], 2)}
    benchmark.extra_info.update(figures)
    print(f"\nsearch vs fused add, {n}²: {figures}")


@pytest.mark.skipif(not faiss_available(), reason='faiss-cpu is not installed (pip install "vprbench[scale]")')
def test_knn_faiss_against_dense(benchmark):
    n = size(benchmark, 10000)
    ref, query = route(n, seed=3)
    got = benchmark.pedantic(nearest, args=(ref, query, "l2", 5), kwargs={"backend": "faiss"}, rounds=1, iterations=1)
    t0 = time.perf_counter()
    want = nearest(ref, query, "l2", 5, backend="dense")
    t_dense = time.perf_counter() - t0
    assert (got[0] == want[0]).mean() > 0.999  # random data: (near-)ties are rare, not impossible
    if n <= 2000:
        np.testing.assert_array_equal(want[0], top_k(pairwise_distances(ref, query, "l2"), 5))
    if benchmark.stats is None:
        return
    figures = {"n": n, "faiss_s": round(benchmark.stats.stats.min, 3), "dense_blocked_s": round(t_dense, 3)}
    benchmark.extra_info.update(figures)
    print(f"\nk-NN l2 {n}²: {figures}")
