"""Checkpoints on disk and between processes: ``torch.save`` out, ``torch.load(weights_only=True)`` in.

A checkpoint is data (docs/architecture.md invariant 8). torch's weights-only unpickler builds tensors,
dicts, lists, tuples, sets, strings, numbers and ``None`` — and, allowed here, NumPy arrays,
scalars and dtypes (:func:`~vprbench.store.object_arrays.numpy_pickle_globals`), which a plugin's ``state_dict`` may hold — and refuses
every other global, so a file replaced in a shared ``$VPRBENCH_CACHE`` cannot run code when a
node reads it: it is reported as a damaged entry and trained again.

A state that could not be read back that way (a ``Path``, a dataclass, a custom object) is
refused when it is *saved* (:func:`checkpoint_bytes`), with the global torch named, so a method
never writes a checkpoint that every later run would throw away.

**One format** (issue 25 item 4): every checkpoint vprbench writes is an :func:`envelope` —
``{"format", "kind", "method", …}`` — of one of three kinds: ``fitted`` (a fitted method in the
checkpoint cache, :mod:`vprbench.engine.fitting`: its ``state`` and how it was made), ``weights`` (a
learned torch method's ``state_dict()``, :mod:`vprbench.plugins.learned`) and ``partial`` (an
epoch loop's resumable state, :mod:`vprbench.plugins.epoch_loop`). :func:`open_envelope` checks
kind and method, and reads the three layouts written before it (format 2 and unversioned) as
this one, so no cached checkpoint is trained again.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from vprbench.errors import MethodError
from vprbench.store.object_arrays import numpy_pickle_globals


def load_checkpoint(source: str | Path | bytes) -> Any:
    """Read a checkpoint (a file or ``torch.save`` bytes) with ``weights_only=True``.

    Raises:
        pickle.UnpicklingError: the file names a global outside the allowed set (it was not
            written by vprbench, or was replaced); other errors for damaged files. Callers treat
            either as a damaged entry.
    """
    import torch

    target = io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else source
    allowed = [(obj, f"{module}.{name}") for (module, name), obj in numpy_pickle_globals().items()]
    with torch.serialization.safe_globals(allowed):
        return torch.load(target, map_location="cpu", weights_only=True)


def checkpoint_bytes(state: Any, owner: str) -> bytes:
    """``torch.save(state)`` as bytes, checked to load back with :func:`load_checkpoint`.

    Raises:
        MethodError: ``state`` holds a value the weights-only reader refuses (names ``owner``,
            the value's type and the fix).
    """
    import torch

    buffer = io.BytesIO()
    torch.save(state, buffer)
    data = buffer.getvalue()
    try:
        load_checkpoint(data)
    except Exception as exc:  # noqa: BLE001 - any refusal: say which global, in one line
        text = str(exc)
        detail = next((line.strip() for line in text.splitlines() if "Unsupported global" in line), "")
        detail = detail.split(" was not an allowed global")[0].replace("WeightsUnpickler error: ", "")
        raise MethodError(f"{owner}: its checkpoint state holds a value that cannot be stored as data "
                          f"({detail or type(exc).__name__}); keep only tensors, NumPy arrays and plain types "
                          "(numbers, strings, lists, dicts) in state_dict()") from None
    return data


#: Version of the checkpoint envelope (bump when its layout changes).
CHECKPOINT_FORMAT = 3
KINDS = ("fitted", "weights", "partial")


def envelope(kind: str, method: str, **fields: Any) -> dict[str, Any]:
    """A checkpoint of ``kind`` (:data:`KINDS`) of method ``method``: the format, kind, method name
    and ``fields`` (the kind's own)."""
    return {"format": CHECKPOINT_FORMAT, "kind": kind, "method": method, **fields}


def _current(state: dict[str, Any]) -> dict[str, Any]:
    """An envelope written before format 3, in this format (the same fields under their new names)."""
    if "format" in state or "kind" in state:
        legacy = state.get("format") == 2 and "kind" not in state  # a learned method's weights until now
        return {**state, "format": CHECKPOINT_FORMAT, "kind": "weights"} if legacy else state
    if "epochs_done" in state:  # an epoch loop's partial checkpoint
        return {"format": CHECKPOINT_FORMAT, "kind": "partial", "method": None, **state}
    if "name" in state:  # the checkpoint cache's file: the state was under "method", the name under "name"
        rest = {k: v for k, v in state.items() if k not in ("name", "method")}
        return {"format": CHECKPOINT_FORMAT, "kind": "fitted", "method": state["name"], "state": state.get("method"),
                **rest}
    return state


def open_envelope(state: Any, kind: str, method: str | None, fix: str) -> dict[str, Any]:
    """``state`` as a checkpoint envelope of ``kind`` for ``method`` (``None``: any method).

    Raises:
        MethodError: anything else (names the method, the format and ``fix``).
    """
    state = _current(state) if isinstance(state, dict) else state
    ok = (isinstance(state, dict) and state.get("kind") == kind and state.get("format") == CHECKPOINT_FORMAT
          and (method is None or state.get("method") in (method, None)))
    if not ok:
        got = (f"{state.get('kind')} of {state.get('method')!r}, format {state.get('format')}"
               if isinstance(state, dict) else type(state).__name__)
        raise MethodError(f"method {method!r}: not a {method} checkpoint ({kind}) of format {CHECKPOINT_FORMAT} "
                          f"(got {got}); {fix}")
    return state
