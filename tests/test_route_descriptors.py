"""A long route with a large float descriptor in bounded memory (docs/large-datasets.md,
"Nordland's length"): the route script's generated HDF5 file scored by ``precomputed`` end to end,
and the copy such a run used to make — the descriptor file read whole by ``precomputed`` and kept
— bounded by measuring what each step allocates (``tracemalloc`` counts NumPy's buffers; the
degenerate-descriptor check's copies: tests/test_degenerate_memory.py)."""
from __future__ import annotations

import csv
import importlib.util
import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from vprbench.plugins.method_registry import create_method
from vprbench.store.descriptor_files import write_descriptors

ROUTE_RUN = Path(__file__).parent / "benchmarks" / "route_run.py"


def _route_run():
    spec = importlib.util.spec_from_file_location("route_run", ROUTE_RUN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _peak(fn):
    """``(fn(), peak bytes fn allocated on top of what was live before)``."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        out = fn()
        return out, tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()


# ----------------------------------------------------------------------- precomputed's reads
def _matrix_file(tmp_path, suffix=".h5"):
    rng = np.random.default_rng(2)
    names = [f"{c}/{i:06d}" for c in ("spring", "summer", "fall", "winter") for i in range(2000)]
    matrix = rng.standard_normal((len(names), 256), dtype=np.float32)  # 8 MB
    if suffix == ".h5":
        path = write_descriptors(tmp_path / "d.h5", names, matrix, {"metric": "l2"})
    else:
        path = tmp_path / "d.npy"
        np.save(path, matrix)
        path.with_suffix(".txt").write_text("\n".join(names) + "\n")
    return path, names, matrix


@pytest.mark.parametrize("suffix", [".h5", ".npy"])
def test_precomputed_reads_only_the_rows_it_describes(tmp_path, suffix):
    path, names, matrix = _matrix_file(tmp_path, suffix)
    import h5py  # noqa: F401 - its import is not what is measured

    method = create_method("precomputed", {"file": str(path), "metric": "l2"})
    summer = names[2000:4000]
    got, peak = _peak(lambda: method.describe_images(summer))
    np.testing.assert_array_equal(got, matrix[2000:4000])
    assert got.dtype == np.float32 and got.flags.c_contiguous
    # One condition is a quarter of the file, read straight into the result (plus the file's 8000
    # names); before, the whole matrix was read (and kept) first, then the rows copied out of it.
    assert peak < 0.5 * matrix.nbytes, f"describing 1 of 4 conditions allocated {peak / 2**20:.1f} MiB of {matrix.nbytes / 2**20:.1f}"
    # Any order, repeats and gaps: the file's rows for those names, in that order.
    pick = [names[5], names[7000], names[6], names[5], names[2]]
    np.testing.assert_array_equal(method.describe_images(pick), matrix[[5, 7000, 6, 5, 2]])


def test_precomputed_still_refuses_a_broken_matrix_file_before_reading_it(tmp_path):
    import h5py

    from vprbench.errors import ConfigError

    path = tmp_path / "dup.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("names", data=np.array(["a/0", "a/0"], dtype=object), dtype=h5py.string_dtype())
        f.create_dataset("descriptors", data=np.zeros((2, 3), np.float32))
    method = create_method("precomputed", {"file": str(path), "metric": "l2"})
    with pytest.raises(ConfigError, match=r"precomputed.file: descriptor file .*dup.h5: image name 'a/0' appears more than once"):
        method.describe_images(["a/0"])


# -------------------------------------------------------------------------- the route script
def test_route_descriptors_are_written_in_blocks_under_the_route_names(tmp_path):
    import h5py

    from vprbench.plugins.dataset_registry import get_dataset

    route_run = _route_run()
    route_run.write_route_descriptors(tmp_path / "warm.h5", 1, 8)  # imports, the dataset registry
    path = tmp_path / "route.h5"
    made, peak = _peak(lambda: route_run.write_route_descriptors(path, 300, 4096, chunk=64))
    assert made["rows"] == 1200 and made["dim"] == 4096
    ds = get_dataset("synthetic-seasons", **route_run.ROUTE_PARAMS, test_frames=300)
    with h5py.File(path, "r") as f:
        assert [n.decode() for n in f["names"][()]] == [n for c in ds.conditions for n in ds.image_names(c, "test")]
        assert f["descriptors"].shape == (1200, 4096) and f["descriptors"].dtype == np.float32
        assert f.attrs["metric"] == "l2"
    assert peak < 0.25 * 1200 * 4096 * 4  # blocks of 64 rows, not the 19 MiB matrix


@pytest.mark.slow
def test_route_script_scores_a_generated_descriptor_without_rendering_a_frame(tmp_path, capsys):
    figures = _route_run().main(["--frames", "300", "--dim", "64", "--scratch", str(tmp_path / "route"), "--jobs", "1"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == figures
    assert figures["rc"] == 0 and figures["dim"] == 64 and figures["generated"]["rows"] == 1200
    assert figures["frame_files"] == 0 and "frames" not in figures["stages"]  # precomputed reads no frame
    assert figures["peak_one_process_rss_mb"] > 0 and figures["cpu_s"] > 0
    rows = list(csv.DictReader(open(next((tmp_path / "route" / "runs").glob("*/metrics.csv")))))
    assert len(rows) == 12 and {r["status"] for r in rows} == {"ok"} and {r["matcher"] for r in rows} == {"seqslam", "single"}
    assert {int(r["n_queries"]) for r in rows} == {300}
    for matcher, (lo, hi) in figures["auc"].items():  # places told apart, not perfectly: neither 0 nor 1
        assert 0.01 < lo <= hi < 0.99, (matcher, lo, hi)


def test_precomputed_converts_a_float64_matrix_row_by_row_as_it_converted_it_whole(tmp_path):
    import h5py

    rng = np.random.default_rng(3)
    matrix = rng.standard_normal((50, 7)) * 1e3  # float64
    names = [f"a/{i:06d}" for i in range(50)]
    with h5py.File(tmp_path / "f64.h5", "w") as f:
        f.create_dataset("names", data=np.array(names, dtype=object), dtype=h5py.string_dtype())
        f.create_dataset("descriptors", data=matrix)
    method = create_method("precomputed", {"file": str(tmp_path / "f64.h5"), "metric": "l2"})
    got = method.describe_images(names[10:20] + names[:3])
    np.testing.assert_array_equal(got, matrix.astype(np.float32)[list(range(10, 20)) + [0, 1, 2]])
    assert got.dtype == np.float32


# ------------------------------------------------------------------ l2 on many references
@pytest.mark.parametrize("threads", [1, 2])
def test_l2_squares_the_references_a_block_at_a_time_with_the_same_bytes(monkeypatch, threads):
    """The l2 distances square the references NORM_ROWS rows at a time (the whole ``r * r`` of a
    27,592 × 4096 route was a 452 MB temporary per block of queries): the same bytes as at once."""
    import torch

    from vprbench.scoring import distances

    rng = np.random.default_rng(4)
    ref = rng.standard_normal((1000, 96), dtype=np.float32) * 3
    query = rng.standard_normal((300, 96), dtype=np.float32) * 3
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        r, q = torch.from_numpy(ref), torch.from_numpy(query)
        at_once = ((r * r).sum(1, keepdim=True) + (q * q).sum(1)[None, :] - 2.0 * (r @ q.T)).clamp_(min=0).sqrt_()
        squared = []
        real = torch.Tensor.split
        monkeypatch.setattr(torch.Tensor, "split", lambda t, n, *a: squared.append(n) or real(t, n, *a))
        monkeypatch.setattr(distances, "NORM_ROWS", 128)
        blocked = distances.pairwise_distances(ref, query, "l2", block=100)
    finally:
        torch.set_num_threads(before)
    np.testing.assert_array_equal(blocked, at_once.numpy())
    assert squared == [128] * 3  # one split per query block: 8 blocks of at most 128 references each


def test_the_tiled_cells_overflow_check_copies_neither_condition():
    """Before a tiled cell, its finite descriptors' largest magnitude decides whether distances could
    overflow; it was taken from an ``|x|`` copy of each condition (452 MB at 27,592 × 4096)."""
    from vprbench.scoring.cell_scoring import non_finite_distances

    rng = np.random.default_rng(5)
    r = rng.standard_normal((2000, 512), dtype=np.float32)
    q = rng.standard_normal((2000, 512), dtype=np.float32)
    q[7, 3] = -40.0  # the largest magnitude, negative
    bad, peak = _peak(lambda: non_finite_distances(r, q, "l2"))
    assert bad == 0
    assert peak < 0.5 * r.nbytes, f"the check allocated {peak / 2**20:.1f} MiB for {r.nbytes / 2**20:.1f} MiB"  # isfinite's booleans
    huge = np.full((3, 4), 1e19, np.float32)  # (2·1e19)² · 4 overflows float32: the distances are counted
    assert non_finite_distances(huge, -huge, "l2") == 9
