"""Hostile input, round three (issue 24), items 6–9: a poisoned pin, and plugins that change the
process around them — the working directory and other process-wide state, threads left running,
``KeyboardInterrupt`` / ``GeneratorExit`` raised by method code.

Process-level behaviour (threads, the end of the process) is tested on the CLI in a subprocess,
with a timeout; the rest in this process through ``vprbench.cli.main``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import shutil
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from loopback_server import LoopbackServer
from test_downloads import GP_FILE, _sha, _zip, gardens_point_zip
from test_runner import make_route

from vprbench.cli import main
from vprbench.datasets.downloads import install

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("registries")  # every registry put back after each test (tests/conftest.py)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def plugin(folder: Path, name: str, body: str, *, head: str = "", hook: str = "describe") -> Path:
    """A ``--plugin`` file registering method ``name``: 16-D mean-pooled grey frames, with ``body``
    run at the start of ``hook`` (``describe``, ``fit``, ``__init__``) and ``head`` at import."""
    path = folder / f"{name.replace('-', '_')}.py"
    call = {"describe": "def describe(self, frames):\n    {body}\n    return self._d(frames)",
            "__init__": "def __init__(self, *a, **k):\n    super().__init__(*a, **k)\n    {body}"}[hook]
    path.write_text(textwrap.dedent(f"""\
        import os, signal, sys, threading, warnings
        import numpy as np
        from vprbench import Method, register_method
        {head}

        @register_method({name!r})
        class M(Method):
            \"\"\"Test plugin.\"\"\"
            metric = "l2"
            input_size = (16, 8)

            def _d(self, frames):
                return frames.reshape(len(frames), 8, -1).mean(axis=2).astype(np.float32).reshape(len(frames), -1)[:, :16]

        """) + textwrap.indent(call.replace("{body}", body.replace("\n", "\n    ")), "    ") + "\n"
        + ("" if hook == "describe" else "\n    def describe(self, frames):\n        return self._d(frames)\n"))
    return path


def run_args(route, out, *extra, methods="seqslam-sad"):
    return ["run", "--methods", methods, "--datasets", str(route), "--out", str(out), "--run-id", "r",
            "--set", "matcher.ds=4", "--set", "dataset.tolerance=1", *extra]


def methods_csv(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "methods.csv").set_index("method")


# ------------------------------------------------------------------------- 6. a poisoned pin
@pytest.fixture
def server():
    with LoopbackServer() as s:
        yield s


def test_an_error_page_is_never_pinned_and_the_real_archive_installs_on_the_next_try(server, tmp_path, monkeypatch,
                                                                                        capsys):
    root = tmp_path / "data"
    monkeypatch.setenv("VPRBENCH_DATA_ROOT", str(root))
    url = f"/gardens-point/{GP_FILE}"
    server.files[url] = b"<html><body><h1>503 Service Unavailable</h1></body></html>\n"
    download = ["datasets", "download", "gardens-point", "--mirror", server.url, "--trust-unverified"]
    assert main(download) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert GP_FILE in err and "neither a zip nor a tar archive (an HTML page" in err and "nothing was pinned" in err
    assert "run the command again" in err
    assert install.read_pins(root) == {}  # before: the error page's digest, refusing the real file forever
    assert not (root / ".downloads" / "gardens-point" / GP_FILE).exists()  # so the next try fetches it anew
    data = gardens_point_zip()
    server.files[url] = data
    assert main(download) == 0
    assert install.read_pins(root)[f"gardens-point/{GP_FILE}"]["sha256"] == _sha(data)
    assert install.read_manifest(root / "gardens-point")["files"][0]["sha256"] == _sha(data)


def test_an_archive_that_does_not_convert_is_not_pinned_and_says_where_it_is(server, tmp_path, monkeypatch, capsys):
    root = tmp_path / "data"
    monkeypatch.setenv("VPRBENCH_DATA_ROOT", str(root))
    server.files[f"/gardens-point/{GP_FILE}"] = _zip({"readme.txt": b"not the dataset"})
    assert main(["datasets", "download", "gardens-point", "--mirror", server.url, "--trust-unverified"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not the expected one" in err and "nothing was pinned" in err and str(root / ".downloads") in err
    assert install.read_pins(root) == {} and not (root / "gardens-point").exists()
    # deleted as the message says, the real file installs
    (root / ".downloads" / "gardens-point" / GP_FILE).unlink()
    server.files[f"/gardens-point/{GP_FILE}"] = gardens_point_zip()
    assert main(["datasets", "download", "gardens-point", "--mirror", server.url, "--trust-unverified"]) == 0


# ------------------------------------------------------------ 7. a plugin that changes the cwd
def test_a_plugin_that_changes_the_working_directory_moves_nothing_of_the_run(tmp_path, cache, monkeypatch, capsys):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    elsewhere.mkdir()
    make_route(work / "route", n=16)
    plugin(work, "wanderer", f"os.chdir({str(elsewhere)!r})")
    monkeypatch.chdir(work)
    code = main(run_args("route", "results", "--plugin", "wanderer.py", methods="wanderer,seqslam-sad"))
    assert code == 0, capsys.readouterr()
    assert os.getcwd() == str(work)
    folder = work / "results" / "r"
    assert json.loads((folder / "run.json").read_text())["status"] == "complete"
    assert (methods_csv(folder)["status"] == "ok").all()
    assert list(elsewhere.iterdir()) == []  # before: a 'complete' run.json and run.log landed here
    log = (folder / "run.log").read_text()
    assert "method 'wanderer' (describe) changed the working directory; restored" in log


def test_process_wide_state_a_method_changes_is_put_back_and_named(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", n=16)
    body = ("os.umask(0o077); torch.set_num_threads(3); np.seterr(all='raise'); warnings.simplefilter('error');"
            " signal.signal(signal.SIGINT, signal.SIG_IGN); os.environ['VPRBENCH_PROGRESS'] = '1';"
            " np.random.seed(123); torch.set_default_dtype(torch.float64)")
    plugin(tmp_path, "meddler", body, head="import torch")
    umask = os.umask(0o022)
    os.umask(umask)
    before = (umask, torch.get_num_threads(), np.geterr(), list(warnings.filters), signal.getsignal(signal.SIGINT),
              os.environ.get("VPRBENCH_PROGRESS"), torch.get_default_dtype())
    code = main(run_args(route, tmp_path / "out", "--plugin", str(tmp_path / "meddler.py"),
                         methods="meddler,seqslam-sad"))
    assert code == 0, capsys.readouterr()
    umask = os.umask(0o022)
    os.umask(umask)
    after = (umask, torch.get_num_threads(), np.geterr(), list(warnings.filters), signal.getsignal(signal.SIGINT),
             os.environ.get("VPRBENCH_PROGRESS"), torch.get_default_dtype())
    assert after == before
    log = (tmp_path / "out" / "r" / "run.log").read_text()
    line = next(line for line in log.splitlines() if "method 'meddler' (describe) changed" in line)
    for what in ("the umask", "NumPy's floating-point error handling", "the VPRBENCH_* environment variables",
                 "the SIGINT/SIGTERM handlers", "torch's thread count", "torch's default dtype"):
        assert what in line, line
    assert (methods_csv(tmp_path / "out" / "r")["status"] == "ok").all()


def test_a_plugin_that_changes_the_cwd_at_import_still_finds_the_relative_dataset(tmp_path, cache, monkeypatch,
                                                                                  capsys):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    elsewhere.mkdir()
    make_route(work / "route", n=16)
    plugin(work, "importer", "pass", head=f"os.chdir({str(elsewhere)!r})")
    monkeypatch.chdir(work)
    assert main(run_args("route", "results", "--plugin", "importer.py", methods="importer,seqslam-sad")) == 0
    assert "plugin 'importer.py' (import) changed the working directory; restored" in capsys.readouterr().out
    assert (methods_csv(work / "results" / "r")["status"] == "ok").all() and list(elsewhere.iterdir()) == []


# ------------------------------------------------------------ 8. a thread that is no daemon
def cli(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "VPRBENCH_PROGRESS": "0"}
    return subprocess.run([sys.executable, "-m", "vprbench.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


THREAD = "threading.Thread(target=threading.Event().wait, name='plugin-forever').start()"


def test_a_thread_left_by_describe_does_not_keep_the_run_alive(tmp_path, cache):
    route = make_route(tmp_path / "route", n=16)
    plugin(tmp_path, "spawner", THREAD)
    proc = cli(*run_args(route, tmp_path / "out", "--plugin", str(tmp_path / "spawner.py"),
                         methods="spawner,seqslam-sad"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((tmp_path / "out" / "r" / "run.json").read_text())["status"] == "complete"
    assert "run folder:" in proc.stdout and "next: vprbench report" in proc.stdout  # flushed before the exit
    (warning,) = [line for line in proc.stderr.splitlines() if "thread" in line]
    assert "'plugin-forever'" in warning and "exiting without waiting for them" in warning


def test_a_thread_started_at_import_does_not_keep_list_alive(tmp_path):
    plugin(tmp_path, "spawner", "pass", head=THREAD)
    proc = cli("list", "--plugin", str(tmp_path / "spawner.py"), cwd=tmp_path, timeout=90)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "spawner" in proc.stdout and "'plugin-forever'" in proc.stderr


# ------------------------------------------------- 9. KeyboardInterrupt and friends from a method
@pytest.mark.parametrize("raised", ["KeyboardInterrupt", "GeneratorExit"])
def test_an_interrupt_a_method_raises_itself_fails_only_that_method(tmp_path, cache, capsys, raised):
    route = make_route(tmp_path / "route", n=16)
    plugin(tmp_path, "raiser", f"raise {raised}('from the method')")
    args = run_args(route, tmp_path / "out", "--plugin", str(tmp_path / "raiser.py"), methods="raiser,seqslam-sad")
    for _ in range(2):  # and a resume does the same, not an abort
        assert main(args) == 1  # one method failed; before: 130 (KeyboardInterrupt) or a traceback (GeneratorExit)
        out = capsys.readouterr()
        assert "Traceback" not in out.err and "interrupted" not in out.err
        methods = methods_csv(tmp_path / "out" / "r")
        assert methods.loc["seqslam-sad", "status"] == "ok" and methods.loc["raiser", "status"] == "failed"
        assert methods.loc["raiser", "reason"].startswith(f"the method raised {raised}: from the method without any "
                                                          "Ctrl-C")
        assert json.loads((tmp_path / "out" / "r" / "run.json").read_text())["status"] == "complete"


def test_a_real_ctrl_c_inside_a_method_still_stops_the_run(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", n=16)
    plugin(tmp_path, "pressed", "signal.raise_signal(signal.SIGINT)")
    assert main(run_args(route, tmp_path / "out", "--plugin", str(tmp_path / "pressed.py"),
                         methods="seqslam-sad,pressed")) == 130
    assert "interrupted: finished cells are kept" in capsys.readouterr().err
    assert json.loads((tmp_path / "out" / "r" / "run.json").read_text())["status"] == "partial"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the run's own handler is gone


@pytest.mark.parametrize("where", ["import", "__init__"])
def test_an_interrupt_raised_at_import_or_construction_is_one_line(tmp_path, cache, capsys, where):
    route = make_route(tmp_path / "route", n=16)
    if where == "import":
        plugin(tmp_path, "early", "pass", head="raise KeyboardInterrupt")
        want = "plugin '{p}' failed to import: KeyboardInterrupt"
    else:
        plugin(tmp_path, "early", "raise GeneratorExit('no')", hook="__init__")
        want = "method 'early' cannot be created: GeneratorExit: no"
    path = str(tmp_path / "early.py")
    assert main(run_args(route, tmp_path / "out", "--plugin", path, methods="early")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and want.format(p=path) in err, err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------ the same families, other commands
def test_export_of_a_run_whose_plugin_changes_the_cwd_writes_under_its_out(tmp_path, cache, monkeypatch, capsys):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    elsewhere.mkdir()
    make_route(work / "route", n=16)
    plugin(work, "wanderer", f"os.chdir({str(elsewhere)!r})")
    monkeypatch.chdir(work)
    assert main(run_args("route", "results", "--plugin", "wanderer.py", methods="wanderer,seqslam-sad")) == 0
    shutil.rmtree(cache)  # descriptors recomputed by the export: the plugin's describe runs again
    assert main(["export", "r", "--results", "results", "--out", "exported"]) == 0, capsys.readouterr().err
    assert os.getcwd() == str(work) and list(elsewhere.iterdir()) == []
    assert sorted(p.name for p in (work / "exported").rglob("*.h5")) == ["seqslam-sad.h5", "wanderer.h5"]


def test_a_keyboard_interrupt_raised_by_fit_under_train_is_one_line(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", n=16)
    path = tmp_path / "learner.py"
    path.write_text(textwrap.dedent("""\
        import numpy as np
        from vprbench import Method, register_method

        @register_method("learner")
        class Learner(Method):
            \"\"\"Raises KeyboardInterrupt while training.\"\"\"
            learned = True
            input_size = (16, 8)

            def fit(self, train, workdir=None):
                raise KeyboardInterrupt

            def describe(self, frames):
                return frames.reshape(len(frames), -1)[:, :8].astype(np.float32)
        """))
    assert main(["train", "learner", "--plugin", str(path), "--datasets", str(route),
                 "--set", "dataset.tolerance=1", "--set", "dataset.train_frames=8", "--set", "dataset.test_frames=8"]) \
        == 2  # before: 130, "interrupted"
    err = capsys.readouterr().err.strip()
    assert err == ("error: method 'learner' failed to train: the method raised KeyboardInterrupt without any Ctrl-C; "
                   "a method reports a problem by raising an Exception (vprbench.MethodError), and only a real "
                   "Ctrl-C stops the run")
