"""What a run shows while it works: progress bars on a terminal, plain lines in ``run.log``.

Progress bars are drawn only when standard error is a terminal: piped into a file they would
add hundreds of carriage-return lines for a handful of lines of content
(``VPRBENCH_PROGRESS=1`` forces them, ``0`` hides them). Messages go through :func:`say`, which
prints above any bar and appends to the run's ``run.log`` while :func:`logging_to` is active.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Iterator, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")
_LOG: list[Path] = []  # stack of active run logs (innermost last)


def bars_enabled() -> bool:
    """True when progress bars should be drawn (a terminal, unless ``VPRBENCH_PROGRESS`` says)."""
    forced = os.environ.get("VPRBENCH_PROGRESS")
    if forced in ("0", "1"):
        return forced == "1"
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def progress(iterable: Iterable[T], *, disable: bool = False, **kwargs) -> Iterator[T]:
    """``tqdm(iterable, …)``, hidden where :func:`bars_enabled` is false."""
    return tqdm(iterable, disable=disable or not bars_enabled(), **kwargs)


def say(message: str) -> None:
    """Print one line (above any progress bar) and append it to the active ``run.log``."""
    tqdm.write(message, file=sys.stdout)
    if _LOG:
        stamp = datetime.now(timezone.utc).strftime("%H:%M:%S")
        try:
            with open(_LOG[-1], "a", encoding="utf-8") as fh:
                fh.write(f"{stamp} {message}\n")
        except OSError:
            pass  # the log is a convenience; never fail a run over it


@contextmanager
def logging_to(path: Path) -> Iterator[None]:
    """While active, :func:`say` also appends to ``path``."""
    _LOG.append(Path(path))
    try:
        yield
    finally:
        _LOG.pop()
