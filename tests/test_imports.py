"""The core's arrows point one way, and its pure modules cost nothing to import."""
import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["vprbench.scoring.metrics", "vprbench.scoring.matching", "vprbench.scoring.ground_truth",
                                    "vprbench.scoring.pairs", "vprbench.params", "vprbench.store.run_format",
                                    "vprbench.plugins.dataset_registry", "vprbench.datasets.configs"])
def test_pure_core_modules_import_neither_opencv_nor_torch(module):
    code = (f"import sys, {module}\n"
            "heavy = [m for m in ('cv2', 'torch', 'torchvision', 'vprbench.datasets.base', 'vprbench.methods') "
            "if m in sys.modules]\n"
            "assert not heavy, heavy\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_vprbench_list_and_help_import_no_method():
    code = ("import sys, contextlib, io\nfrom vprbench.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['list']) == 0\n"
            "heavy = [m for m in ('torch', 'torchvision', 'cv2') if m in sys.modules]\nassert not heavy, heavy\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


HEAVY_FOR_THE_CLI = ("pandas", "scipy", "torch", "matplotlib")


@pytest.mark.parametrize("argv", [["--help"], ["list"], ["datasets", "--help"], ["run", "--help"],
                                  ["train", "--help"], ["export", "--help"]],
                         ids=lambda a: " ".join(a))
def test_instant_commands_import_no_heavy_library(argv):
    """`vprbench --help`, `vprbench list` and the sub-commands' `--help` load only the command they
    run (issue 20 item 6): none of pandas, SciPy, torch or matplotlib, which cost most of a second."""
    code = ("import sys, contextlib, io\nfrom vprbench.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main(sys.argv[1:])\n    except SystemExit as exc:\n        assert exc.code == 0, exc.code\n"
            f"heavy = [m for m in {HEAVY_FOR_THE_CLI!r} if m in sys.modules]\nassert not heavy, heavy\n")
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_a_partial_parser_still_parses_every_command_the_full_one_does():
    """Building only one command's options changes nothing of how that command is parsed."""
    from vprbench.cli import COMMANDS, build_parser

    full = build_parser()
    for argv in (["run", "--methods", "all", "--threads", "1"], ["list", "--check"], ["export", "R", "--top-k", "3"],
                 ["train", "mdfl", "--seed", "2"], ["report", "R1", "--examples", "0"], ["datasets", "list"]):
        assert argv[0] in COMMANDS
        assert vars(build_parser(argv[0]).parse_args(argv)) == vars(full.parse_args(argv))


def test_a_report_without_figures_loads_no_matplotlib(tmp_path):
    """``vprbench report --no-figures`` (tables and pages only) does not import matplotlib (half a
    second): report.html embedded the figure type at import time."""
    from tests.report_fixtures import write_fake_run

    write_fake_run(tmp_path, "r", epochs=2)
    code = ("import sys, contextlib, io\nfrom vprbench.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['report', 'r', '--results', {str(tmp_path)!r}, '--no-figures']) == 0\n"
            "assert 'matplotlib' not in sys.modules\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
