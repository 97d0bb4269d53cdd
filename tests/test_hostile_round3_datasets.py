"""Issue 24 (hostile input, round three), items 1–4 and 10: datasets, layouts and ground truth.

Every test builds the small dataset the issue describes and asserts what the code before the fix
did not do: refuse in one line that names the file and the fix, or read every file it was given.
"""
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from layout_fixtures import gt_matrix_layout, utm_layout
from test_runner import make_route

from vprbench.cli import main
from vprbench.datasets import get_dataset
from vprbench.datasets.folder import FolderDataset
from vprbench.datasets.image_files import read_image
from vprbench.errors import DatasetError


def run(route, out, *extra):
    return main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(out), "--run-id", "r",
                 "--set", "matcher.ds=4", *extra])


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def shifted_route(root: Path) -> Path:
    """The CricaVPR#6 copy: the first 3 summer and the last 3 winter frames lost; 37 frames each."""
    make_route(root, conditions=("summer", "winter"), n=40)
    for p in sorted((root / "summer").iterdir())[:3] + sorted((root / "winter").iterdir())[-3:]:
        p.unlink()
    return root


# ------------------------------------------------- 1. equal counts, names that do not line up
def test_equal_counts_with_shifted_names_are_refused_in_one_line(tmp_path, capsys):
    route = shifted_route(tmp_path / "route")
    out = tmp_path / "results"
    assert run(route, out) == 2
    err = one_line(capsys)
    assert "frame 0 of summer (0003.png) with frame 0 of winter (0000.png)" in err
    assert "0003.png's number is frame 3 of winter" in err
    assert "only in summer (3): 0037.png, 0038.png, 0039.png" in err and "only in winter (3): 0000.png" in err
    assert "--set dataset.check_names=false" in err
    assert not (out / "r").exists()


def test_check_names_false_opens_the_shifted_folders_and_says_so(tmp_path):
    ds = FolderDataset(shifted_route(tmp_path / "route"), check_names=False)
    assert ds.n_frames("summer") == ds.n_frames("winter") == 37
    assert any("check_names=false" in n for n in ds.order_notes)


@pytest.mark.parametrize("stems", [
    ("image{:04d}", "image{:04d}"),
    ("summer_{:d}", "winter_{:05d}"),  # other text, other padding: the same frame numbers
    ("2023-01-15_{:04d}", "2023-07-20_{:04d}"),  # a date, then the frame number
    ("{:04d}_cam0", "{:04d}_cam0"),  # the last number is no index: the first one is
])
def test_names_whose_frame_numbers_agree_open(tmp_path, stems):
    for c, stem in zip(("a", "b"), stems):
        (tmp_path / c).mkdir()
        for i in range(6):
            _tiny_png(tmp_path / c / f"{stem.format(i)}.png")
    ds = FolderDataset(tmp_path)
    assert ds.n_frames("a") == 6
    assert not any("not checked" in n for n in ds.order_notes), ds.order_notes


def test_shifted_decimal_timestamps_are_refused(tmp_path):
    for c, start in (("day", 0), ("night", 2)):
        (tmp_path / c).mkdir()
        for i in range(start, start + 6):
            _tiny_png(tmp_path / c / f"1700000000.{i + 1}.png")
    with pytest.raises(DatasetError, match=r"frame 0 of day \(1700000000\.1\.png\) with frame 0 of night "
                                           r"\(1700000000\.3\.png\).*night has no frame numbered like 1700000000\.1\.png"):
        FolderDataset(tmp_path)


def test_independent_numbers_and_names_without_digits_are_noted_not_checked(tmp_path):
    for c, start in (("monday", 1700000000), ("tuesday", 1700086400)):
        (tmp_path / c).mkdir()
        for i in range(5):
            _tiny_png(tmp_path / c / f"{start + i}.25.png")
    ds = FolderDataset(tmp_path)
    assert any("numbers never meet" in n and "1700000000.25.png" in n for n in ds.order_notes), ds.order_notes
    for c in ("x", "y"):
        (tmp_path / "letters" / c).mkdir(parents=True)
        for s in ("alpha", "beta", "gamma"):
            _tiny_png(tmp_path / "letters" / c / f"{s}.png")
    ds = FolderDataset(tmp_path / "letters")
    assert any("not every name carries its own frame number" in n for n in ds.order_notes), ds.order_notes


def test_dangling_symlinks_are_refused_naming_the_link(tmp_path, capsys):
    route = make_route(tmp_path / "route", conditions=("summer", "winter"), n=40)
    for c, i in (("summer", 5), ("winter", 30)):  # one lost frame each, at different positions: equal counts
        (route / c / f"{i:04d}.png").unlink()
        os.symlink(tmp_path / "gone" / f"{c}.png", route / c / f"{i:04d}.png")
    assert run(route, tmp_path / "results") == 2
    err = one_line(capsys)
    assert f"{route / 'summer' / '0005.png'} is a symbolic link to {tmp_path / 'gone' / 'summer.png'}, which does not exist" in err
    assert "remove the link" in err


def test_a_dangling_condition_folder_link_is_refused(tmp_path):
    route = make_route(tmp_path / "route", conditions=("summer", "winter"), n=8)
    os.symlink(tmp_path / "unmounted" / "autumn", route / "autumn")
    with pytest.raises(DatasetError, match=r"autumn is a symbolic link to .*unmounted/autumn, which does not exist.*"
                                           "a condition folder would be lost"):
        FolderDataset(route)


def test_positions_csv_rows_for_lost_files_are_noted(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=6)
    for c in ("a", "b"):
        rows = "\n".join(f"{i:04d}.png,{10.0 * i},0" for i in range(6))
        (route / c / "positions.csv").write_text("filename,x,y\n" + rows + "\n")
    (route / "b" / "0002.png").unlink()
    ds = FolderDataset(route)
    assert ds.n_frames("b") == 5
    assert any("positions.csv has rows for 1 file(s) that b/ does not hold (first: 0002.png)" in n
               for n in ds.order_notes), ds.order_notes


def test_real_folders_open_with_their_names_checked(real_data):
    for name, conditions in (("nordland_640x360_clip", ("summer", "winter")), ("gardenspoint10", None)):
        ds = FolderDataset(real_data / name, conditions=conditions)
        assert not any("not checked" in n for n in ds.order_notes), ds.order_notes
    ds = get_dataset(str(real_data / "corridor"))
    assert ds.n_frames("query") == ds.n_frames("ref") == 111


# -------------------------------------------------------- 2. GTsoft that does not hold GThard
@pytest.mark.parametrize("how", ["swapped", "disjoint"])
def test_gtsoft_that_does_not_hold_gthard_is_refused(tmp_path, capsys, how):
    root = gt_matrix_layout(tmp_path / "g", n=12, soft=False)
    idx = np.arange(12)
    hard, near = np.eye(12, dtype=bool), np.abs(idx[:, None] - idx[None, :]) <= 2
    if how == "swapped":
        np.savez(root / "GT.npz", GThard=near, GTsoft=hard)
    else:
        np.savez(root / "GT.npz", GThard=hard, GTsoft=near & ~hard)
    assert run(root, tmp_path / "results") == 2
    err = one_line(capsys)
    assert f"{root / 'GT.npz'}: " in err and "GThard entries are not in GTsoft" in err
    assert ("look swapped" in err) == (how == "swapped")
    assert "save GTsoft = GThard | (near places)" in err


# --------------------------------------------------- 3. VPR-Bench rows of more than two entries
def test_vpr_bench_rows_with_more_than_two_entries_are_refused(tmp_path):
    route = make_route(tmp_path / "vb", conditions=("query", "ref"), n=6)
    gt = np.empty(6, dtype=object)
    for q in range(6):
        gt[q] = np.array([q, q, min(q + 1, 5)], dtype=object)  # [query, ref, ref]: not the format
    np.save(route / "ground_truth_new.npy", gt, allow_pickle=True)
    with pytest.raises(DatasetError, match=r"ground_truth_new\.npy: the row for query 0 has 3 entries; a row is "
                                           r"\[query_index, \[ref_indices…\]\].*\[q, \[r1, r2\]\]"):
        get_dataset(str(route))


# ------------------------------------------------- 4. a UTM layout's sub-folder that is a link
def test_utm_sub_folder_links_are_followed_and_loops_refused(tmp_path):
    root = utm_layout(tmp_path / "p", n_db=40, train=False)
    db = root / "images" / "test" / "database"
    (db / "a").mkdir()
    (tmp_path / "elsewhere").mkdir()
    files = sorted(db.glob("*.png"))
    for p in files[:20]:
        p.rename(db / "a" / p.name)
    for p in files[20:]:
        p.rename(tmp_path / "elsewhere" / p.name)
    os.symlink(tmp_path / "elsewhere", db / "b")
    ds = get_dataset(str(root))
    assert ds.n_frames("database") == 40
    assert ds.image_names("database", "test")[-1].startswith("database/b/@")
    assert all(len(m) for m in ds.ground_truth("database", "queries").matches)  # every query has its places
    os.symlink(db, db / "a" / "up")
    with pytest.raises(DatasetError, match=r"database/a/up leads to .*database, which is already walked"):
        get_dataset(str(root))
    os.unlink(db / "a" / "up")
    os.symlink(tmp_path / "gone", db / "c")
    with pytest.raises(DatasetError, match=r"database/c is a symbolic link to .*gone, which does not exist"):
        get_dataset(str(root))


# --------------------------------------------------------------- 10. images too large to decode
def _png_header(path: Path, width: int, height: int) -> Path:
    """A PNG whose IHDR says ``width`` × ``height`` (RGB, 8 bit) with one tiny IDAT: cheap to write."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 16))
                     + chunk(b"IEND", b""))
    return path


def _tiny_png(path: Path) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((8, 8, 3), 100, np.uint8))
    return path


def _jpeg_header(path: Path, width: int, height: int) -> Path:
    """A JPEG start: SOI, an APP0 segment, then a baseline SOF0 frame header of ``width`` × ``height``."""
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, height, width, 3) + bytes([1, 0x11, 0, 2, 0x11, 0, 3, 0x11, 0])
    path.write_bytes(b"\xff\xd8" + app0 + sof + b"\xff\xd9")
    return path


@pytest.mark.parametrize("side", [50_000, 20_000])
def test_an_image_over_the_pixel_limit_fails_the_method_naming_the_file(tmp_path, side):
    """Like a damaged frame: the method that decodes it fails, its reason names the file and the limit."""
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=8)
    huge = _png_header(route / "b" / "0003.png", side, side)
    assert run(route, tmp_path / "results") == 1
    methods = pd.read_csv(tmp_path / "results" / "r" / "methods.csv")
    assert methods["status"].tolist() == ["failed"]
    reason = methods["reason"][0]
    assert f"image {huge} is {side}x{side} = {side * side:,} pixels" in reason
    assert "more than vprbench decodes from one file (268,435,456 = 2^28)" in reason


def test_header_sizes_of_every_format_vprbench_reads(tmp_path):
    import cv2

    from vprbench.datasets.image_header import MAX_IMAGE_PIXELS, header_size

    assert MAX_IMAGE_PIXELS == 2 ** 28
    img = np.random.default_rng(0).integers(0, 255, (37, 53, 3), dtype=np.uint8)
    for ext in ("png", "jpg", "bmp", "tif", "ppm", "pgm", "webp"):
        path = tmp_path / f"x.{ext}"
        assert cv2.imwrite(str(path), img[:, :, 0] if ext == "pgm" else img)
        assert header_size(path) == (53, 37), ext
    cv2.imwrite(str(tmp_path / "p.jpg"), img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    cv2.imwrite(str(tmp_path / "l.webp"), img, [cv2.IMWRITE_WEBP_QUALITY, 101])  # lossless
    assert header_size(tmp_path / "p.jpg") == header_size(tmp_path / "l.webp") == (53, 37)
    assert header_size(_png_header(tmp_path / "h.png", 50_000, 40_000)) == (50_000, 40_000)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    assert header_size(tmp_path / "junk.png") is None  # left to the decoder, which names it


def test_a_jpeg_over_the_pixel_limit_is_refused_and_one_under_it_is_decoded(tmp_path):
    big = _jpeg_header(tmp_path / "big.jpg", 30_000, 30_000)
    with pytest.raises(DatasetError, match=r"big\.jpg is 30000x30000 = 900,000,000 pixels"):
        read_image(big)
    assert read_image(_tiny_png(tmp_path / "ok.png")).shape == (8, 8, 3)


def test_an_opencv_exception_names_the_file(tmp_path, monkeypatch):
    import cv2

    path = _tiny_png(tmp_path / "x.png")

    def fails(*_a, **_k):
        raise cv2.error("OpenCV(4.x) loadsave.cpp:77: error: (-215:Assertion failed) pixels <= CV_IO_MAX_IMAGE_PIXELS")

    monkeypatch.setattr(cv2, "imread", fails)
    with pytest.raises(DatasetError, match=r"image .*x\.png cannot be decoded \(OpenCV: .*CV_IO_MAX_IMAGE_PIXELS\)"):
        read_image(path)


# ------------------------------------------------- the same families, further: precomputed files
def test_precomputed_complex_descriptors_are_refused_not_truncated(tmp_path):
    from vprbench.errors import ConfigError
    from vprbench.plugins.method_registry import create_method

    np.save(tmp_path / "d.npy", np.array([[1 + 2j, 3], [4, 5 - 1j]], dtype=np.complex64))
    (tmp_path / "d.txt").write_text("a/000000\na/000001\n")
    m = create_method("precomputed", {"file": str(tmp_path / "d.npy"), "metric": "l2"})
    with pytest.raises(ConfigError, match=r"d\.npy with names .*d\.txt: descriptors are complex64, not real numbers"):
        m.describe_images(["a/000000"])


def test_precomputed_names_with_a_byte_order_mark_or_not_utf8(tmp_path):
    from vprbench.errors import ConfigError
    from vprbench.plugins.method_registry import create_method

    np.save(tmp_path / "d.npy", np.arange(4, dtype=np.float32).reshape(2, 2))
    (tmp_path / "d.txt").write_bytes("\ufeffa/000000\na/000001\n".encode("utf-8"))  # Notepad's UTF-8
    m = create_method("precomputed", {"file": str(tmp_path / "d.npy"), "metric": "l2"})
    np.testing.assert_array_equal(m.describe_images(["a/000000"]), [[0, 1]])
    (tmp_path / "d.txt").write_bytes(b"a/\xe9t\xe9\na/000001\n")  # Latin-1
    m = create_method("precomputed", {"file": str(tmp_path / "d.npy"), "metric": "l2"})
    with pytest.raises(ConfigError, match=r"image names .*d\.txt \(for .*d\.npy\) are not readable UTF-8 text"):
        m.describe_images(["a/000000"])


# ---------------------------- ground truth that counts images: natural and plain text order differ
def test_explicit_ground_truth_notes_names_whose_text_order_differs(tmp_path):
    for c in ("query", "ref"):
        for i in range(12):
            _tiny_png(tmp_path / "vb" / c / f"img{i}.png")
    gt = np.empty(12, dtype=object)
    for q in range(12):
        gt[q] = np.array([q, [q]], dtype=object)
    np.save(tmp_path / "vb" / "ground_truth_new.npy", gt, allow_pickle=True)
    ds = get_dataset(str(tmp_path / "vb"))
    assert any("ground_truth_new.npy counts the images of ref/" in n and "(image 2 is img2.png)" in n
               and "would put img10.png there" in n for n in ds.order_notes), ds.order_notes
    root = gt_matrix_layout(tmp_path / "g", n=12)  # zero-padded names: one order, no note
    assert not any("counts the images" in n for n in get_dataset(str(root)).order_notes)
