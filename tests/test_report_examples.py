"""The qualitative example strips: which queries are shown, in which order."""
import numpy as np
import pandas as pd

from vprbench.report.examples import pick_examples


def predictions(rows):
    return pd.DataFrame(rows, columns=["matcher", "query", "best_ref", "confidence", "correct", "has_match", "soft"])


def test_false_positives_first_by_confidence_then_correct_ones():
    pred = predictions([
        ("single", 0, 3, 0.2, 0, 1, 0),       # wrong, low confidence
        ("single", 1, 1, 0.9, 1, 1, 0),       # correct, most confident
        ("single", 2, 7, 0.8, 0, 0, 0),       # no true match: a false positive
        ("single", 3, 2, 0.95, 0, 1, 1),      # soft ("don't care"): never shown as wrong
        ("single", 4, -1, np.nan, 0, 1, 0),   # unscored
        ("single", 5, 5, 0.5, 1, 1, 0),       # correct
        ("single", 6, 6, 0.6, 0, 1, 0),       # wrong
    ])
    assert pick_examples(pred, 8)["query"].tolist() == [2, 6, 0, 1, 5]
    assert pick_examples(pred, 2)["query"].tolist() == [2, 6]


def test_thumbnails_come_from_a_cached_copy_without_rendering(monkeypatch, tmp_path):
    import vprbench.datasets.synthetic.dataset as synthetic_mod
    from vprbench.datasets.image_files import resize_frame
    from vprbench.plugins.dataset_registry import get_dataset

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    ds = get_dataset("synthetic-seasons", train_frames=0, gap=0, test_frames=12)
    cached = ds.frames("winter", "test", (128, 96), "rgb")
    ds.frames("winter", "test", (64, 32), "gray")  # smaller and grey: never the source of a picture

    def no_render(*a, **k):
        raise AssertionError("a thumbnail was rendered although the split is cached")

    monkeypatch.setattr(synthetic_mod, "render_frame", no_render)
    fresh = get_dataset("synthetic-seasons", train_frames=0, gap=0, test_frames=12)
    shown = fresh.test_frames_at("winter", np.array([3, 0, 11]), (96, 64))
    assert shown.shape == (3, 64, 96, 3)
    assert all(np.array_equal(shown[k], resize_frame(cached[i], (96, 64))) for k, i in enumerate([3, 0, 11]))
    monkeypatch.undo()
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    big = fresh.test_frames_at("winter", np.array([1]), (160, 100))  # larger than any copy: rendered
    assert big.shape == (1, 100, 160, 3)


def test_one_example_figure_per_dataset_as_png_unless_pdf_is_asked_for(tmp_path, monkeypatch):
    from vprbench.cli import main

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "results"
    assert main(["run", "--methods", "seqslam-sad", "--out", str(out), "--run-id", "r", "--set",
                 "dataset.train_frames=0", "--set", "dataset.gap=0", "--set", "dataset.test_frames=30"]) == 0
    assert main(["report", "r", "--results", str(out)]) == 0
    figures = {p.name for p in (out / "r" / "figures").iterdir()}
    assert {n for n in figures if n.startswith("examples")} == {"examples_synthetic-seasons.png"}
    assert "pr_synthetic-seasons_seqslam.pdf" in figures  # the plots keep their PDF
    assert main(["report", "r", "--results", str(out), "--figure-format", "png,pdf"]) == 0
    figures = {p.name for p in (out / "r" / "figures").iterdir()}
    assert {"examples_synthetic-seasons.png", "examples_synthetic-seasons.pdf"} <= figures


def test_a_run_folder_without_its_dataset_keeps_its_example_figure(tmp_path, monkeypatch, capsys):
    """The run stores the thumbnails its example figures show (``examples/``); the report reads only
    them: a run folder copied to a machine without the dataset draws the same figure."""
    import shutil

    from layout_fixtures import gt_matrix_layout
    from vprbench.cli import main
    from vprbench.datasets import get_dataset
    from vprbench.store.run_format import predictions_path, thumbnail_path
    from vprbench.store.thumbnails import THUMB, read_thumbnails

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    data = gt_matrix_layout(tmp_path / "stlucia")
    out = tmp_path / "results"
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(out), "--run-id", "r",
                 "--set", "matcher.ds=4"]) == 0
    # the thumbnails are the dataset's frames at THUMB size, for exactly the frames the figure shows
    ds = get_dataset(str(data))
    ref, query = ds.condition_pairs(False)[0]
    pred = pd.read_csv(predictions_path(out / "r", ds.name, "seqslam-sad", ref, query))
    shown = {query: set(), ref: set()}
    for _, rows in pred.groupby("matcher"):
        picked = pick_examples(rows)
        assert len(picked) > 0
        shown[query] |= set(picked["query"])
        shown[ref] |= set(picked["best_ref"])
    for condition, idx in shown.items():
        idx = np.array(sorted(idx))
        assert np.array_equal(read_thumbnails(out / "r", ds.name, condition, idx), ds.test_frames_at(condition, idx, THUMB))
    stored = {p.relative_to(out / "r" / "examples" / ds.name).as_posix()
              for p in (out / "r" / "examples" / ds.name).rglob("*.png")}
    assert stored == {f"{c}/{i}.png" for c, idx in shown.items() for i in idx}
    assert thumbnail_path(out / "r", ds.name, query, 3) == out / "r" / "examples" / ds.name / query / "3.png"

    assert main(["report", "r", "--results", str(out), "--figure-format", "png"]) == 0
    drawn = (out / "r" / "figures" / f"examples_{ds.name}.png").read_bytes()
    # another machine: the run folder elsewhere, no dataset, no cache
    moved = tmp_path / "other" / "results"
    shutil.copytree(out, moved)
    shutil.rmtree(data)
    shutil.rmtree(tmp_path / "cache")
    shutil.rmtree(moved / "r" / "figures")
    capsys.readouterr()
    assert main(["report", "r", "--results", str(moved), "--figure-format", "png"]) == 0
    assert "example figures" not in capsys.readouterr().out
    assert (moved / "r" / "figures" / f"examples_{ds.name}.png").read_bytes() == drawn

    # a folder without its thumbnails (written before runs stored them): one line says so, the rest is drawn
    shutil.rmtree(moved / "r" / "examples")
    (moved / "r" / "figures" / f"examples_{ds.name}.png").unlink()
    assert main(["report", "r", "--results", str(moved), "--figure-format", "png"]) == 0
    assert (f"example figures for {ds.name} (r) skipped: the run folder lacks its thumbnails (examples/; "
            "runs store them since 2026-12: rerun to get them)") in capsys.readouterr().out
    assert not (moved / "r" / "figures" / f"examples_{ds.name}.png").exists()
    assert (moved / "r" / "figures" / f"pr_{ds.name}_seqslam.png").exists()
    # more examples than a run stores: capped, and said
    assert main(["report", "r", "--results", str(out), "--figure-format", "png", "--examples", "20"]) == 0
    assert ("example figures show at most 8 queries per cell and matcher (the thumbnails a run stores), not 20"
            in capsys.readouterr().out)


def test_a_damaged_thumbnail_is_not_used(tmp_path):
    """``read_thumbnails`` gives ``None`` (the report then skips the figure with one note line) for a
    missing file, bytes that are no PNG, a PNG of another size, and a file too large to be one."""
    import cv2

    from vprbench.store.run_format import thumbnail_path
    from vprbench.store.thumbnails import MAX_BYTES, THUMB, read_thumbnails, write_thumbnails

    frames = np.random.default_rng(0).integers(0, 255, (3, THUMB[1], THUMB[0], 3), dtype=np.uint8)
    asked = []

    def frames_at(condition, idx, size):
        asked.append((condition, list(idx), size))
        return frames[idx]

    assert write_thumbnails(tmp_path, "d", "c", [0, 2], frames_at) == 2
    assert write_thumbnails(tmp_path, "d", "c", [0, 1, 2], frames_at) == 1  # only the one it lacks
    assert asked == [("c", [0, 2], THUMB), ("c", [1], THUMB)]
    assert np.array_equal(read_thumbnails(tmp_path, "d", "c", np.array([2, 0, 1])), frames[[2, 0, 1]])
    assert read_thumbnails(tmp_path, "d", "c", np.array([3])) is None  # missing
    path = thumbnail_path(tmp_path, "d", "c", 1)
    path.write_bytes(b"not a png")
    assert read_thumbnails(tmp_path, "d", "c", np.array([1])) is None
    path.write_bytes(cv2.imencode(".png", np.zeros((10, 10, 3), np.uint8))[1].tobytes())
    assert read_thumbnails(tmp_path, "d", "c", np.array([1])) is None
    path.write_bytes(b"\0" * (MAX_BYTES + 1))
    assert read_thumbnails(tmp_path, "d", "c", np.array([0, 1])) is None
