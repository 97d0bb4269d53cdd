"""The bounded-memory SeqSLAM must give the dense path's results: same best references, the same
confidences (bit for bit on CPU; asserted to 1e-6), on the matcher's test matrices and larger ones."""
import tracemalloc

import numpy as np
import pytest
import torch

from seqslam_oracle import oracle_seqslam
from test_matching import structured_matrix
from vprbench.scoring.distances import pairwise_distances
from vprbench.errors import ConfigError
from vprbench.scoring.matching import SeqSLAMConfig, seqslam
from seqslam_from_matrix import seqslam_from_matrix

from vprbench.scoring.seqslam_tiled import estimate_bytes, plan, seqslam_from_descriptors, seqslam_tiled


def assert_same(got, want):
    np.testing.assert_array_equal(got.best_ref, want.best_ref)
    np.testing.assert_allclose(got.confidence, want.confidence, rtol=0, atol=1e-6, equal_nan=True)


def matrix(kind, seed):
    rng = np.random.default_rng(seed)
    if kind == "random":
        return rng.random((45, 38)).astype(np.float32)
    if kind == "structured":
        return structured_matrix(50, 40, rng)
    if kind == "structured_fast":
        return structured_matrix(70, 40, rng, speed=1.2, offset=0)
    if kind == "constant_rows":
        D = rng.random((40, 30)).astype(np.float32)
        D[5:9] = 0.5  # zero-spread contrast windows
        return D
    if kind == "wide":  # n_ref < n_query
        return structured_matrix(30, 90, rng, speed=0.3, offset=0)
    if kind == "large_random":
        return rng.random((1500, 1300)).astype(np.float32)
    return structured_matrix(1400, 1700, rng, speed=0.8, offset=20, noise=1.0)  # large_structured


KINDS = ["random", "structured", "structured_fast", "constant_rows", "wide"]
CONFIGS = {
    "default": SeqSLAMConfig(),
    "plain": SeqSLAMConfig(enhance=False),
    "ds4": SeqSLAMConfig(ds=4, v_min=0.5, v_max=1.5),
    "ds20": SeqSLAMConfig(ds=20),
    "ds20_stepped": SeqSLAMConfig(ds=20, speeds="stepped"),
    "odd_ds_small_block": SeqSLAMConfig(ds=9, block_size=3, r_window=4, contrast_window=5),
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cfg", CONFIGS, ids=str)
@pytest.mark.parametrize("chunk", [1, 3, 7, 1024])
def test_matrix_path_equals_dense(kind, cfg, chunk):
    D = matrix(kind, 0)
    config = CONFIGS[cfg]
    assert_same(seqslam_from_matrix(D, config, chunk=chunk), seqslam(D, config))


@pytest.mark.parametrize("keep", [0, 1, 3, 100])
@pytest.mark.parametrize("cfg", ["default", "plain"])
def test_kept_chunks_change_only_the_work(keep, cfg):
    D = matrix("large_structured", 1)[:300, :1000]
    info = {}
    got = seqslam_from_matrix(D, CONFIGS[cfg], chunk=128, keep=keep, info=info)
    np.testing.assert_array_equal(got.best_ref, seqslam(D, CONFIGS[cfg]).best_ref)
    np.testing.assert_array_equal(got.confidence, seqslam(D, CONFIGS[cfg]).confidence)
    assert info["recomputed_chunks"] == (8 - min(keep, 8) if cfg == "default" else 0)


@pytest.mark.parametrize("kind,seed", [("random", 0), ("random", 1), ("structured", 2), ("structured_fast", 3),
                                       ("constant_rows", 4)])
def test_matrix_path_matches_the_loop_oracle(kind, seed):
    D = matrix(kind, seed)
    res = seqslam_from_matrix(D, SeqSLAMConfig(block_size=7), chunk=5)
    best, conf = oracle_seqslam(D)
    np.testing.assert_array_equal(res.best_ref, best)
    np.testing.assert_allclose(res.confidence, conf, rtol=1e-4, atol=1e-5, equal_nan=True)


@pytest.mark.parametrize("kind", ["large_random", "large_structured"])
@pytest.mark.parametrize("chunk", [100, 1024])
def test_large_matrices_bit_for_bit(kind, chunk):
    D = matrix(kind, 5)
    got, want = seqslam_from_matrix(D, chunk=chunk), seqslam(D)
    assert got.scored.sum() == D.shape[1] - 10
    np.testing.assert_array_equal(got.best_ref, want.best_ref)
    np.testing.assert_array_equal(got.confidence, want.confidence)  # not only close: the same float64s


@pytest.mark.parametrize("cfg", ["default", "plain", "ds20_stepped"])
def test_torch_on_cpu_equals_numpy(cfg):
    D = matrix("large_structured", 6)[:500, :700]
    config = CONFIGS[cfg]
    want = seqslam_from_matrix(D, config, chunk=128)
    assert_same(seqslam_from_matrix(D, config, chunk=128, device="cpu"), want)
    assert_same(seqslam_from_matrix(D, config, chunk=1024, device="cpu"), want)


def descriptors(n_ref, n_query, dim=32, seed=0):
    """A route: query i revisits place 0.9·i + 7, with noise on both traversals."""
    rng = np.random.default_rng(seed)
    places = np.cumsum(rng.standard_normal((n_ref, dim)), axis=0).astype(np.float32)
    ref = places + 0.5 * rng.standard_normal((n_ref, dim)).astype(np.float32)
    where = np.clip((7 + 0.9 * np.arange(n_query)).astype(int), 0, n_ref - 1)
    query = places[where] + 0.5 * rng.standard_normal((n_query, dim)).astype(np.float32)
    return ref, query


@pytest.mark.parametrize("metric", ["l1", "l2", "cosine"])
@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_descriptor_path_equals_dense_over_several_chunks(metric, backend):
    ref, query = descriptors(300, 2300)  # 3 chunks of 1024: the dense path's distance blocks
    want = seqslam(pairwise_distances(ref, query, metric))
    info = {}
    got = seqslam_from_descriptors(ref, query, metric, backend=backend, info=info)
    assert info["chunk"] == 1024 and info["passes"] == 2
    np.testing.assert_array_equal(got.best_ref, want.best_ref)
    np.testing.assert_array_equal(got.confidence, want.confidence)


@pytest.mark.parametrize("metric", ["l1", "l2", "cosine"])
def test_small_chunks_agree_to_float32_rounding(metric):
    """Chunks other than 1024 change a matrix product's rounding (l2, cosine), not the matches."""
    ref, query = descriptors(200, 600, seed=1)
    want = seqslam(pairwise_distances(ref, query, metric), SeqSLAMConfig(ds=6))
    for backend in ("numpy", "torch"):
        got = seqslam_from_descriptors(ref, query, metric, SeqSLAMConfig(ds=6), backend=backend, chunk=50)
        assert_same(got, want)


@pytest.mark.parametrize("n_query", [0, 3, 10, 11])
def test_too_few_queries_left_unscored_like_dense(n_query):
    D = np.random.default_rng(2).random((20, n_query)).astype(np.float32)
    got, want = seqslam_from_matrix(D, chunk=4), seqslam(D)
    assert_same(got, want)
    assert got.scored.sum() == max(0, n_query - 10)


def traced_peak(fn):
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_grows_with_the_chunk_not_with_the_queries():
    rng = np.random.default_rng(3)
    n_ref = 400
    D_big = rng.random((n_ref, 6000), dtype=np.float32)
    D_small = D_big[:, :600]
    config = SeqSLAMConfig(block_size=64)
    small = traced_peak(lambda: seqslam_from_matrix(D_small, config, chunk=64))
    big = traced_peak(lambda: seqslam_from_matrix(D_big, config, chunk=64))
    wider = traced_peak(lambda: seqslam_from_matrix(D_big, config, chunk=512))
    results = 6000 * 16  # the per-query outputs (best_ref, confidence) do grow with N_query
    assert big <= 1.1 * small + results
    assert big <= estimate_bytes(n_ref, config, 64, 64) + results
    assert wider - small >= 0.9 * 4 * n_ref * (512 - 64)  # the slab is chunk-sized
    assert wider <= estimate_bytes(n_ref, config, 512, 64) + results
    assert big < D_big.nbytes / 4
    dense = traced_peak(lambda: seqslam(D_big, config))
    assert dense > D_big.nbytes  # the dense path holds an enhanced copy: what tiling avoids


def test_plan_keeps_30000_references_under_1_gib():
    p = plan(30000, SeqSLAMConfig(), memory_mb=1024, metric="l2")
    assert p["chunk"] == 1024 and p["bytes"] < 2**30
    assert plan(30000, SeqSLAMConfig(), memory_mb=300, metric="l2")["chunk"] < 1024
    with pytest.raises(ConfigError, match="memory_mb"):
        plan(30000, SeqSLAMConfig(), memory_mb=1, metric="l2")


def test_wrong_inputs_fail_clearly():
    ref, query = descriptors(50, 40)
    with pytest.raises(ConfigError, match="metric"):
        seqslam_from_descriptors(ref, query, "hamming")
    with pytest.raises(ValueError, match="shapes"):
        seqslam_from_descriptors(ref, query[:, :5], "l2")
    with pytest.raises(ValueError, match="backend"):
        seqslam_from_descriptors(ref, query, "l2", device="cuda", backend="numpy")
    with pytest.raises(ValueError, match="expected"):
        seqslam_tiled(lambda a, b: np.zeros((3, b - a), np.float32), 4, 30)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device: the GPU path runs only where torch sees one")
@pytest.mark.parametrize("metric", ["l1", "l2", "cosine"])
def test_cuda_agrees_with_cpu(metric):
    """On a GPU, matrix products and float64 prefix sums round differently: close, same matches."""
    ref, query = descriptors(800, 2300, seed=4)
    want = seqslam_from_descriptors(ref, query, metric)
    got = seqslam_from_descriptors(ref, query, metric, device="cuda")
    assert (got.best_ref == want.best_ref).mean() >= 0.999
    close = got.best_ref == want.best_ref
    np.testing.assert_allclose(got.confidence[close], want.confidence[close], rtol=0, atol=1e-5, equal_nan=True)
    D = matrix("large_structured", 7)
    got, want = seqslam_from_matrix(D, device="cuda"), seqslam(D)
    np.testing.assert_array_equal(got.best_ref, want.best_ref)
    np.testing.assert_allclose(got.confidence, want.confidence, rtol=0, atol=1e-5, equal_nan=True)


def test_the_default_budget_comes_from_the_machine_within_a_cap_shared_by_the_workers(tmp_path):
    """Half the available memory, at most 2 GiB for all the cells scored at once: the --jobs
    workers share it (before: each worker took half of what it found available, 10 GiB here), and
    at least 1 GiB per cell."""
    from vprbench.scoring.tiled_plan import DEFAULT_CAP_MB, DEFAULT_MEMORY_MB, machine_memory_mb

    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       25165824 kB\nMemAvailable:   20971520 kB\n")  # 24 GiB, 20 GiB available
    budget, why = machine_memory_mb(str(meminfo))
    assert budget == DEFAULT_CAP_MB == 2048 and "50% of the 20.0 GiB available, at most 2048 MiB" in why
    budget2, why2 = machine_memory_mb(str(meminfo), workers=2)
    assert budget2 == 1024 and "shared by 2 workers" in why2
    assert machine_memory_mb(str(meminfo), workers=8)[0] == DEFAULT_MEMORY_MB  # the floor per cell
    meminfo.write_text("MemAvailable:   3145728 kB\n")  # 3 GiB available: half of it, under the cap
    assert machine_memory_mb(str(meminfo))[0] == 1536
    p = plan(20000, SeqSLAMConfig(), memory_mb=budget, metric="l1", n_query=20000)
    assert p["chunk"] == 1024 and 10 <= p["keep"] < 20 and p["bytes"] <= budget * 2**20
    assert plan(20000, SeqSLAMConfig(), memory_mb=DEFAULT_MEMORY_MB, metric="l1", n_query=20000)["keep"] < p["keep"]
    meminfo.write_text("MemAvailable:   1048576 kB\n")  # 1 GiB available: the floor
    assert machine_memory_mb(str(meminfo))[0] == DEFAULT_MEMORY_MB
    info = {}
    ref, query = descriptors(100, 2100)
    seqslam_from_descriptors(ref, query, "l1", info=info)
    assert info["memory_mb"] >= DEFAULT_MEMORY_MB and "available" in info["memory_from"]
    assert info["kept_chunks"] == info["n_chunks"] == 3 and info["recomputed_chunks"] == 0
