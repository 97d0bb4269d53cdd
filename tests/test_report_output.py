"""vprbench report: figures, report.html (rendered in headless Chromium), the CLI.

All run folders here come from ``tests/report_fixtures.py`` (made-up values).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess

import matplotlib.image
import pytest

from report_fixtures import FakeMethod, write_fake_run
from vprbench.cli import main as vprbench_main
from vprbench.report.figures import KNOWN_COLORS, method_colors
from vprbench.store.run_reader import load_runs

METHODS = (FakeMethod("mdfl", learned=True), FakeMethod("seqslam-sad"),
           FakeMethod("vgg16", status="skipped", reason="no weights"),
           FakeMethod("my-plugin"))
DATASETS = {"gtav": ["sunny", "rainy", "foggy"], "synthetic-seasons": ["spring", "summer", "fall"]}
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--virtual-time-budget=10000"]


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """One fixture run, reported once with the paper columns; returns (run folder, stdout)."""
    root = tmp_path_factory.mktemp("results")
    run = write_fake_run(root, "r1", datasets=DATASETS, methods=METHODS, epochs=4)
    return run, root


def _report(capsys, *argv):
    code = vprbench_main(["report", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def report_out(reported):
    run, root = reported
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = vprbench_main(["report", "r1", "--results", str(root), "--paper"])
    assert code == 0
    return run, buffer.getvalue()


def test_cli_prints_table1_and_lists_files(report_out):
    run, out = report_out
    assert out.startswith("### Mean AUC over condition pairs — sequence matching (SeqSLAM)")
    assert "| method | gtav | gtav paper | gtav Δ | synthetic-seasons |" in out
    assert "synthetic-seasons: no paper column" in out
    listed = re.findall(r"^  (\S.*)$", out, flags=re.M)
    assert listed and all(os.path.isfile(p) for p in listed)
    names = {os.path.relpath(p, run) for p in listed}
    for expected in ("report.html", "report.md", "tables/table1_auc_seqslam.md",
                     "tables/table1_auc_seqslam.csv", "tables/table1_auc_seqslam.tex",
                     "tables/table1_auc_single.md", "tables/auc_pairs_gtav_seqslam.csv",
                     "tables/retrieval_seqslam.md", "tables/cost.tex",
                     "figures/pr_gtav_seqslam.png", "figures/pr_gtav_seqslam.pdf",
                     "figures/auc_pairs_synthetic-seasons_seqslam.pdf",
                     "figures/speed_size.png", "figures/training_mdfl.png", "tables/grid.csv",
                     "tables/grid_r_at_1.md", "figures/grid_auc.png", "figures/grid_r_at_1.pdf"):
        assert expected in names, expected
    # no training figure for methods that learn nothing, none for skipped ones
    assert not any("training_seqslam" in n or "vgg16" in n for n in names if "figures/" in n)


def test_figures_are_real_images(report_out):
    run, _ = report_out
    pngs = sorted((run / "figures").glob("*.png"))
    assert len(pngs) == 2 + 2 * 2 + 1 + 1  # the grid's two heat maps, PR + AUC bars per dataset, speed/size, mdfl training
    for png in pngs:
        image = matplotlib.image.imread(png)
        assert image.shape[0] > 200 and image.shape[1] > 300, png
        assert image.std() > 0.01, f"{png} is blank"
        pdf = png.with_suffix(".pdf")
        if png.name.startswith("training_"):  # a diagnostic picture: PNG unless PDF is asked for
            assert not pdf.exists()
        else:
            assert pdf.read_bytes()[:5] == b"%PDF-"


def test_one_colour_per_method(tmp_path):
    run = write_fake_run(tmp_path, methods=(FakeMethod("zeta"), FakeMethod("mdfl"),
                                            FakeMethod("alpha"), FakeMethod("bigan")))
    colors = method_colors(load_runs([str(run)], tmp_path))
    assert colors["mdfl"] == KNOWN_COLORS["mdfl"] and colors["bigan"] == KNOWN_COLORS["bigan"]
    assert len(set(colors.values())) == len(colors)
    # separate runs of one method get distinct colours
    write_fake_run(tmp_path, "second", methods=(FakeMethod("mdfl"),))
    rs = load_runs([str(run), "second"], tmp_path, separate=True)
    colors = method_colors(rs)
    assert colors["mdfl@20261212-101500-a1b2c3"] != colors["mdfl@second"]


def test_html_is_self_contained(report_out):
    run, _ = report_out
    page = (run / "report.html").read_text(encoding="utf-8")
    images = re.findall(r'<img [^>]*src="([^"]+)"', page)
    assert len(images) == len(list((run / "figures").glob("*.png")))
    assert all(src.startswith("data:image/png;base64,") for src in images)
    assert not re.search(r'(src|href)="(https?:|//|file:)', page)
    assert "<script" not in page
    assert "r1" in page and "Run r1 is a TEST FIXTURE" in page
    assert "&quot;ordered_pairs&quot;: false" in page  # the run's config is on the page
    assert 'id="table1_auc_seqslam"' in page and "no weights" in page


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if path := shutil.which(name):
            return path
    return None


def test_html_renders_every_figure_in_chromium(report_out, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI to check report.html (.ci/run installs "
                        "Debian's `chromium`), but none was found on PATH")
        pytest.skip("Chromium not installed (apt-get install -y chromium) and CI is unset")
    run, _ = report_out
    page = (run / "report.html").read_text(encoding="utf-8")
    probe = ("<script>window.addEventListener('load', () => { for (const i of document.images)"
             " i.setAttribute('data-natural-width', i.naturalWidth);"
             " document.body.setAttribute('data-probed', '1'); });</script></body>")
    copy = tmp_path / "probe.html"
    copy.write_text(page.replace("</body>", probe), encoding="utf-8")
    result = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
         copy.as_uri()], capture_output=True, text=True, timeout=120)
    dom = result.stdout
    assert 'data-probed="1"' in dom, f"page did not load in Chromium: {result.stderr[-2000:]}"
    widths = [int(w) for w in re.findall(r'data-natural-width="(\d+)"', dom)]
    assert len(widths) == len(list((run / "figures").glob("*.png")))
    assert all(w > 300 for w in widths), widths


def test_report_md_links_figures(report_out):
    run, _ = report_out
    text = (run / "report.md").read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all((run / link).is_file() for link in links)
    assert "## Mean AUC over condition pairs" in text


def test_rerun_removes_stale_outputs(reported, capsys):
    run, root = reported
    stale = run / "figures" / "old_figure.png"
    stale.parent.mkdir(exist_ok=True)
    stale.write_bytes(b"x")
    code, out, _ = _report(capsys, "r1", "--results", root, "--no-figures", "--format", "md",
                           "--out", run)
    assert code == 0 and not stale.exists()
    assert "report.html" not in out and ".tex" not in out


def test_cli_errors_are_one_line(tmp_path, capsys):
    code, _, err = _report(capsys, "missing-run", "--results", tmp_path)
    assert code == 2 and err.startswith("error: run 'missing-run' not found")
    code, _, err = _report(capsys, "--results", tmp_path / "none")
    assert code == 2 and "does not exist" in err
    run = write_fake_run(tmp_path, "broken")
    (run / "methods.csv").unlink()
    code, _, err = _report(capsys, "broken", "--results", tmp_path)
    assert code == 2 and "methods.csv missing" in err
    with pytest.raises(SystemExit):
        vprbench_main(["report", "--format", "docx"])


def test_merging_runs_writes_a_combined_report(tmp_path, capsys):
    for seed in (0, 1):
        write_fake_run(tmp_path, f"s{seed}", seed=seed, datasets={"gtav": ["sunny", "rainy"]},
                       methods=(FakeMethod("mdfl", learned=True), FakeMethod("seqslam-sad")))
    code, out, _ = _report(capsys, "s0", "s1", "--results", tmp_path, "--figure-format", "png")
    assert code == 0
    target = tmp_path / "report-s0_s1"
    assert (target / "report.html").is_file() and (target / "figures" / "pr_gtav_seqslam.png").is_file()
    assert "(n=2)" in out and "--separate-runs" in out
    image = matplotlib.image.imread(target / "figures" / "training_mdfl.png")
    assert image.std() > 0.01
