"""Keeping a method's code from changing the run around it: process-wide state and interrupts.

A method (built-in or ``--plugin``) runs in the benchmark's own process. What its code leaves
behind must not change what the run does next, nor what the other methods compute:

* :func:`kept_process_state` records the process-wide state a method could change — the working
  directory, the umask, the SIGINT/SIGTERM handlers, torch's thread count, default dtype and grad
  mode, NumPy's floating-point error handling and print options, the global NumPy and torch
  random states, the warnings filters and the ``VPRBENCH_*`` environment variables — and puts it
  back when the method's code returns, naming what it had to restore.
* :func:`watching_interrupts` installs a SIGINT handler that notes when Ctrl-C really arrived, so
  that :func:`real_interrupt` tells a user's Ctrl-C (the run stops, keeping what it finished)
  from a ``KeyboardInterrupt`` that a method raised itself (that method fails, the others run).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import warnings
from contextlib import contextmanager
from typing import Any, Callable, Iterator

#: Signals whose handlers a method must leave alone (Ctrl-C, and the polite kill).
_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_WATCH = {"depth": 0, "arrived": False, "previous": None}


def _on_sigint(signum: int, frame: Any) -> None:
    """A real Ctrl-C: note it, then interrupt as Python's own handler does."""
    _WATCH["arrived"] = True
    raise KeyboardInterrupt


@contextmanager
def watching_interrupts() -> Iterator[None]:
    """While active (in the main thread, where Python's default Ctrl-C handler is in place), a
    SIGINT is noted before it raises ``KeyboardInterrupt``; nested uses share one handler."""
    main = threading.current_thread() is threading.main_thread()
    if _WATCH["depth"] == 0:
        if not main or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            yield  # not ours to change (another thread, SIGINT ignored, or the caller's own handler)
            return
        _WATCH["previous"], _WATCH["arrived"] = signal.signal(signal.SIGINT, _on_sigint), False
    _WATCH["depth"] += 1
    try:
        yield
    finally:
        _WATCH["depth"] -= 1
        if _WATCH["depth"] == 0:
            signal.signal(signal.SIGINT, _WATCH["previous"])


def real_interrupt() -> bool:
    """Whether a ``KeyboardInterrupt`` now being handled can have come from the user: a SIGINT
    arrived while :func:`watching_interrupts` was active, or nobody watches (then nothing tells
    them apart and it is taken as the user's). Where SIGINT is ignored (the describing-ahead
    worker) none can."""
    if _WATCH["depth"]:
        return bool(_WATCH["arrived"])
    return signal.getsignal(signal.SIGINT) is not signal.SIG_IGN


def stop_exception(exc: BaseException) -> bool:
    """True for what must stop the run rather than fail one method: a real Ctrl-C."""
    return isinstance(exc, KeyboardInterrupt) and real_interrupt()


def contained_reason(exc: BaseException) -> str:
    """The one-line reason recorded for a method that raised ``exc``, a ``BaseException`` that
    is no ``Exception`` (``KeyboardInterrupt`` without Ctrl-C, ``SystemExit``, ``GeneratorExit``…)."""
    if isinstance(exc, SystemExit):
        return (f"the method called sys.exit({exc.code!r}); a method reports a problem by raising an exception "
                "(vprbench.MethodError), never by exiting")
    return (f"the method raised {type(exc).__name__}{f': {exc}' if str(exc) else ''} without any Ctrl-C; a method "
            "reports a problem by raising an Exception (vprbench.MethodError), and only a real Ctrl-C stops the run")


# ------------------------------------------------------------------------- process-wide state
def _torch() -> Any:
    return sys.modules.get("torch")  # never imported here: a method that did not load it changed nothing of it


def _state() -> dict[str, Any]:
    import numpy as np

    umask = os.umask(0o022)
    os.umask(umask)
    try:
        cwd = os.getcwd()
    except OSError:  # removed under us; nothing to go back to
        cwd = None
    state: dict[str, Any] = {
        "the working directory": cwd,
        "the umask": umask,
        "NumPy's floating-point error handling (np.seterr)": np.geterr(),
        "the VPRBENCH_* environment variables": {k: v for k, v in os.environ.items() if k.startswith("VPRBENCH_")},
    }
    if threading.current_thread() is threading.main_thread():
        state["the SIGINT/SIGTERM handlers"] = [signal.getsignal(s) for s in _SIGNALS]
    torch = _torch()
    if torch is not None:
        state.update({"torch's thread count (torch.set_num_threads)": torch.get_num_threads(),
                      "torch's default dtype": torch.get_default_dtype(),
                      "torch's grad mode": torch.is_grad_enabled()})
    return state


def _quiet_state() -> dict[str, Any]:
    """State restored without a word: libraries change it on their first use too."""
    import numpy as np

    quiet: dict[str, Any] = {"print": np.get_printoptions(), "np_rng": np.random.get_state(),
                             "filters": list(warnings.filters), "showwarning": warnings.showwarning}
    torch = _torch()
    if torch is not None:
        quiet["torch_rng"] = torch.get_rng_state()
    return quiet


def _restore(key: str, value: Any) -> None:
    import numpy as np

    torch = _torch()
    if key == "the working directory":
        os.chdir(value)
    elif key == "the umask":
        os.umask(value)
    elif key.startswith("NumPy's floating"):
        np.seterr(**value)
    elif key.startswith("the VPRBENCH_"):
        for k in [k for k in os.environ if k.startswith("VPRBENCH_") and k not in value]:
            del os.environ[k]
        os.environ.update(value)
    elif key.startswith("the SIGINT"):
        for s, handler in zip(_SIGNALS, value):
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
    elif key.startswith("torch's thread"):
        torch.set_num_threads(value)
    elif key == "torch's default dtype":
        torch.set_default_dtype(value)
    elif key == "torch's grad mode":
        torch.set_grad_enabled(value)


@contextmanager
def kept_process_state(what: str, report: Callable[[str], None] | None = None) -> Iterator[None]:
    """Run a method's code (``what``: e.g. ``"method 'x' (fit)"``), then put back the process-wide
    state it changed (see the module docstring), whether it returned or raised. ``report`` gets
    one line naming what was restored (default: :func:`vprbench.progress.say`, so ``run.log``)."""
    before, quiet = _state(), _quiet_state()
    try:
        yield
    finally:
        after = _state()
        changed = [k for k, v in before.items() if v is not None and k in after and after[k] != v]
        for key in changed:
            try:
                _restore(key, before[key])
            except (OSError, ValueError, RuntimeError):  # e.g. the old directory is gone
                pass
        _restore_quiet(quiet)
        if changed:
            if report is None:
                from vprbench.progress import say as report
            report(f"warning: {what} changed {', '.join(changed)}; restored (a method must leave process-wide "
                   "state as it found it)")


def _restore_quiet(quiet: dict[str, Any]) -> None:
    import numpy as np

    np.set_printoptions(**quiet["print"])
    np.random.set_state(quiet["np_rng"])
    warnings.resetwarnings()  # empties the filters and tells the warnings module they changed
    warnings.filters.extend(quiet["filters"])
    warnings.showwarning = quiet["showwarning"]
    if "torch_rng" in quiet:
        _torch().set_rng_state(quiet["torch_rng"])
