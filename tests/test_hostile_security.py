"""Issue 17, items 1–5: nothing in a dataset, cache or path may run code or write outside its folder.

Every crafted file here tries to run ``touch MARKER`` (through ``os.system``) when it is read; each
test asserts the marker never appears and that nothing was written outside the run folder.
"""
import io
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from test_runner import make_route

from vprbench.cli import main

ROOT = Path(__file__).resolve().parents[1]


class RunsCode:
    """Unpickling this runs ``touch <marker>``: the payload a hostile data file would carry."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def files_under(folder: Path) -> set[Path]:
    return {p for p in Path(folder).rglob("*")}


def vpr_bench_folder(root: Path, n: int = 24) -> Path:
    """A VPR-Bench layout of ``n`` aligned places, ground truth q ↔ q ± 1."""
    make_route(root, conditions=("ref", "query"), n=n)
    gt = np.empty((n, 2), dtype=object)
    for q in range(n):
        gt[q, 0], gt[q, 1] = q, list(range(max(0, q - 1), min(n, q + 2)))
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)
    return root


def hostile_ground_truth(root: Path, marker: Path) -> None:
    """``ground_truth_new.npy`` whose second row's reference list runs code when unpickled."""
    gt = np.load(root / "ground_truth_new.npy", allow_pickle=True)
    gt[1, 1] = RunsCode(marker)
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)


# ------------------------------------------------------------------ 1. ground_truth_new.npy
def test_vpr_bench_ground_truth_that_runs_code_is_refused_in_run_report_and_export(tmp_path, capsys):
    data = vpr_bench_folder(tmp_path / "vprb")
    out = tmp_path / "results"
    marker = tmp_path / "MARKER"
    # A clean run first, so that report and export have a run whose dataset they reopen.
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(out), "--run-id", "clean",
                 "--set", "matcher.ds=4"]) == 0
    hostile_ground_truth(data, marker)
    before = files_under(tmp_path) - files_under(out)
    capsys.readouterr()
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(out), "--run-id", "evil",
                 "--set", "matcher.ds=4"]) == 2
    err = capsys.readouterr().err.strip()
    assert "ground_truth_new.npy" in err and "posix.system" in err and len(err.splitlines()) == 1
    main(["report", "clean", "--results", str(out), "--examples", "2"])  # figures read the thumbnails the run stored
    main(["export", "clean", "--results", str(out)])  # so does export
    assert not marker.exists()
    assert files_under(tmp_path) - files_under(out) == before  # nothing written outside the results


# ---------------------------------------------------------------------- 2. cached checkpoints
def evil_torch_file(path: Path, marker: Path) -> None:
    buffer = io.BytesIO()
    torch.save({"method": RunsCode(marker)}, buffer)
    path.write_bytes(buffer.getvalue())


def test_a_cached_checkpoint_or_partial_checkpoint_that_runs_code_is_retrained_not_run(tmp_path, monkeypatch):
    import toy_learned  # noqa: F401 - registers toy-learned

    from vprbench.engine.config import build_config
    from vprbench.engine.fitting import checkpoint_path
    from vprbench.engine.preflight import load_datasets, make_method
    from vprbench.engine.fitting import ensure_fitted

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    route = make_route(tmp_path / "route", n=20)
    cfg = build_config(None, ["dataset.train_frames=10", "dataset.test_frames=10", "toy-learned.epochs=2"],
                       datasets=[str(route)])
    (ds,) = load_datasets(cfg)
    method = make_method("toy-learned", cfg)
    first = ensure_fitted(method, ds)
    assert not first.from_cache and first.checkpoint.is_file()
    marker = tmp_path / "MARKER"
    evil_torch_file(first.checkpoint, marker)  # anyone who can write the shared cache
    again = ensure_fitted(make_method("toy-learned", cfg), ds)
    assert not marker.exists() and not again.from_cache  # reported damaged, trained again
    # The per-epoch partial checkpoint that a resumed training reads.
    partial = checkpoint_path(method, ds).with_suffix("") / "partial.pt"
    partial.parent.mkdir(parents=True, exist_ok=True)
    evil_torch_file(partial, marker)
    ensure_fitted(make_method("toy-learned", cfg), ds, force=True)
    assert not marker.exists()


# ------------------------------------------------------------------------------ 3. GT.npz
def gt_matrix_folder(root: Path, n: int = 16) -> Path:
    make_route(root, conditions=("ref_day", "query_night"), n=n)
    return root


def write_npz(path: Path, members: dict[str, tuple[tuple[int, ...], str, bytes | None]]) -> None:
    """``GT.npz`` with members ``name → (header shape, dtype, data)``; ``data=None`` streams zeros
    for the whole shape (deflated to about a thousandth of their size)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, (shape, dtype, data) in members.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array_header_1_0(fh, {"descr": dtype, "fortran_order": False, "shape": shape})
                if data is not None:
                    fh.write(data)
                    continue
                left = int(np.prod(shape)) * np.dtype(dtype).itemsize
                chunk = bytes(2**22)
                while left > 0:
                    fh.write(chunk[: min(left, len(chunk))])
                    left -= len(chunk)


@pytest.fixture(autouse=True)
def _linux_peak_memory(request):
    if "expanded" in request.node.name or "decompressed" in request.node.name:
        if not Path("/proc/self/status").is_file():
            pytest.skip("measures peak memory through /proc/self/status (Linux)")


def open_in_subprocess(root: Path) -> tuple[int, str, int]:
    """(exit status, stderr, MB by which peak memory grew) of opening the dataset at ``root``."""
    # VmHWM, this process's own peak (ru_maxrss would start from the parent's peak, kept across exec)
    code = textwrap.dedent(f"""
        import re, sys
        import vprbench
        def peak_kb():
            return int(re.search(r"VmHWM:\\s+(\\d+)", open("/proc/self/status").read()).group(1))
        before = peak_kb()
        try:
            ds = vprbench.get_dataset({str(root)!r})
            ds.ground_truth(*ds.condition_pairs()[0])
        except vprbench.VprbenchError as exc:
            print(exc, file=sys.stderr)
        print((peak_kb() - before) // 1024)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    return out.returncode, out.stderr, int(out.stdout.strip().splitlines()[-1])


EYE = np.eye(16, dtype=bool).tobytes()


def test_gt_npz_arrays_other_than_gthard_and_gtsoft_are_never_decompressed(tmp_path):
    """A small archive with an unused 512 MiB array of zeros: peak memory stays that of the matrices."""
    root = gt_matrix_folder(tmp_path / "tut")
    write_npz(root / "GT.npz", {"GThard": ((16, 16), "|b1", EYE), "GTsoft": ((16, 16), "|b1", EYE),
                                "unused": ((512 * 2**20,), "|u1", None)})
    assert (root / "GT.npz").stat().st_size < 4 * 2**20
    status, err, grown_mb = open_in_subprocess(root)
    assert status == 0 and not err.strip(), err
    assert grown_mb < 200, f"peak memory grew by {grown_mb} MB reading a 16 × 16 ground truth"


def test_gthard_of_the_wrong_shape_is_refused_from_its_header_before_it_is_expanded(tmp_path):
    root = gt_matrix_folder(tmp_path / "tut")
    write_npz(root / "GT.npz", {"GThard": ((20000, 20000), "|b1", None)})  # 400 MB once expanded
    status, err, grown_mb = open_in_subprocess(root)
    assert "GThard has shape (20000, 20000)" in err and "(16, 16)" in err
    assert grown_mb < 200, f"peak memory grew by {grown_mb} MB before the shape was checked"


# ------------------------------------------------------------------------------ 4. --run-id
@pytest.mark.parametrize("run_id", ["../../escape", "/abs/path", ".", "..", "a b", "x/y", ""])
def test_run_id_is_one_safe_folder_name_or_an_error(tmp_path, capsys, run_id):
    route = make_route(tmp_path / "deep" / "route", n=16)
    out = tmp_path / "deep" / "er" / "results"
    out.mkdir(parents=True)
    before = files_under(tmp_path)
    run_id = run_id.replace("/abs/path", str(tmp_path / "abs" / "path"))
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(out), "--run-id", run_id,
                 "--set", "matcher.ds=4"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--run-id" in err and len(err.splitlines()) == 1
    assert files_under(tmp_path) == before  # nothing written anywhere, inside --out or out of it


# ------------------------------------------------------------------ 5. raw HTML, formulas
def test_report_md_escapes_html_in_names_and_csv_tables_quote_formulas(tmp_path):
    evil = "<img src=x onerror=alert(1)>"
    route = make_route(tmp_path / "route", conditions=(evil, "night"), n=16)
    out = tmp_path / "results"
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(out), "--run-id", "r",
                 "--set", "matcher.ds=4", "--set", "dataset.name==HYPERLINK(x)"]) == 0
    assert main(["report", "r", "--results", str(out), "--no-figures"]) == 0
    md = (out / "r" / "report.md").read_text(encoding="utf-8")
    assert "<img" not in md and "&lt;img src=x onerror=alert(1)&gt;" in md
    for table in (out / "r" / "tables").glob("*.md"):
        assert "<img" not in table.read_text(encoding="utf-8")
    cells = [str(v) for t in (out / "r" / "tables").glob("*.csv")
             for v in pd.read_csv(t, dtype=str, keep_default_na=False).to_numpy().ravel()]
    assert "'=HYPERLINK(x)" in cells  # shown as text by a spreadsheet
    assert not any(c.startswith(("=", "+", "@")) for c in cells)
