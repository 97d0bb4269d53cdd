"""Shared fixtures: an isolated cache folder, the registries put back after a test, and the real-data
path from $VPRBENCH_REAL_DATA."""
import os
import sys
from pathlib import Path

import pytest


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory):
    """Every test session gets its own descriptor/checkpoint/frame cache."""
    old = os.environ.get("VPRBENCH_CACHE")
    os.environ["VPRBENCH_CACHE"] = str(tmp_path_factory.mktemp("vprbench-cache"))
    yield
    if old is None:
        os.environ.pop("VPRBENCH_CACHE", None)
    else:
        os.environ["VPRBENCH_CACHE"] = old


@pytest.fixture(autouse=True)
def _one_job_unless_asked(monkeypatch):
    """A run's default ``jobs`` (the CPU count) is one process here: tests patch module functions
    that worker processes would not see. Tests of the workers ask for ``jobs`` themselves
    (tests/test_jobs.py); runs started as subprocesses keep the real default."""
    import vprbench.engine.executors as executors

    monkeypatch.setattr(executors, "default_jobs", lambda threads, device: 1)


#: Module names of the plugin files and packages tests load (forgotten again after each test).
PLUGIN_MODULES = ("vprbench_plugin_", "vprbench_hog", "vprbench_demo_", "vprbench_ext_")


@pytest.fixture
def registries():
    """Every registry (methods, metrics, matchers, layouts) as it was before the test, and the plugin
    modules the test imported forgotten (a later test's ``all`` leaves its plugins out); yields
    :mod:`vprbench.plugins.method_registry`."""
    from vprbench.plugins import method_registry

    saved, modules = method_registry.snapshot(), set(sys.modules)
    yield method_registry
    method_registry.restore(saved)
    for mod in set(sys.modules) - modules:
        if mod.startswith(PLUGIN_MODULES):
            del sys.modules[mod]


@pytest.fixture(scope="session")
def real_data() -> Path:
    """``$VPRBENCH_REAL_DATA`` (``../shared/data`` in CI); tests using it skip where it is unset."""
    root = os.environ.get("VPRBENCH_REAL_DATA")
    if not root:
        pytest.skip("VPRBENCH_REAL_DATA is not set (CI sets it to ../shared/data)")
    path = Path(root)
    if not path.is_dir():
        pytest.fail(f"VPRBENCH_REAL_DATA={root} is not a folder")
    return path
