"""The scaffolding every learned torch method shares, written once (MDFL and BiGAN use it).

:class:`LearnedTorchMethod` gives a learned method:

* seeded construction of its networks without touching the caller's RNG (:meth:`seeded`);
* the frame check against its own input size and colour mode (:meth:`check_frames`);
* the epoch loop with a resumable partial checkpoint keyed by config, code and the training frames
  (:meth:`run_epochs`, which also records the log and the time of resumed epochs);
* its checkpoint as the one envelope of :mod:`vprbench.store.checkpoints` (kind ``weights``,
  :meth:`envelope` / :meth:`open_envelope`): resolved config, seed, weights, training log, plus
  what the method adds;
* profiles resolved into the config dataclass itself (each method's config does this in
  ``__post_init__``), so the fingerprint hashes concrete values.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Callable, ClassVar, TypeVar

import numpy as np
import torch

from vprbench.errors import MethodError
from vprbench.plugins.method import FitReport, Method, TrainSet
from vprbench.plugins.epoch_loop import EpochLoop
from vprbench.store import checkpoints

T = TypeVar("T")


class LearnedTorchMethod(Method):
    """Base of learned methods built from torch modules (see the module docstring)."""

    learned: ClassVar[bool] = True

    def seeded(self, build: Callable[[], T]) -> T:
        """``build()`` under ``torch.manual_seed(seed)``, leaving the global RNG state as it was."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            return build()

    def check_frames(self, frames: Any, where: str) -> np.ndarray:
        """``frames`` as ``(N, H, W, C)`` uint8 at :attr:`input_size` and :attr:`color`.

        Raises:
            MethodError: any other shape or dtype (names the method, the call and the fix).
        """
        frames = np.asarray(frames)
        w, h = self.input_size
        c = 1 if self.color == "gray" else 3
        if frames.ndim != 4 or frames.shape[1:] != (h, w, c) or frames.dtype != np.uint8:
            raise MethodError(f"method {self.name!r}: {where}() needs (N, {h}, {w}, {c}) uint8 "
                              f"{self.color.upper()} frames, got {frames.shape} {frames.dtype}; resize to the method's "
                              f"input_size {self.input_size} in {self.color!r}")
        return frames

    def partial_fingerprint(self, train: TrainSet) -> str:
        """Key of the resumable partial checkpoint: :meth:`training_fingerprint` and the training data."""
        h = hashlib.sha256(self.training_fingerprint().encode())
        h.update(repr(train.frames.shape).encode())
        h.update(np.ascontiguousarray(train.frames).tobytes())
        h.update(np.asarray(train.conditions, dtype=np.int64).tobytes())
        h.update("\x00".join(train.condition_names).encode())
        return h.hexdigest()[:16]

    def run_epochs(self, train: TrainSet, workdir: Path | None, *, modules: dict[str, torch.nn.Module],
                   optimizers: dict[str, torch.optim.Optimizer], epochs: int,
                   epoch_fn: Callable[[int, torch.Generator], dict[str, float]]) -> FitReport:
        """Train ``epochs`` epochs with seeding, logging and a resumable partial checkpoint in
        ``workdir``; returns the :class:`FitReport` that ``fit`` hands to the runner (the log is
        also kept in :attr:`training_log`, which checkpoints carry)."""
        loop = EpochLoop(self.name, modules=modules, optimizers=optimizers, epochs=epochs, seed=self.seed,
                         checkpoint_dir=workdir, fingerprint=self.partial_fingerprint(train))
        self.training_log = loop.run(epoch_fn)
        return FitReport(list(self.training_log), loop.resumed_seconds)

    def envelope(self, weights: dict[str, Any], **extra: Any) -> dict[str, Any]:
        """The checkpoint (kind ``weights``): resolved config, seed, CPU weights, training log, ``extra``."""
        return checkpoints.envelope("weights", self.name, config=self.config_dict(), seed=self.seed, weights=weights,
                                    training_log=[dict(row) for row in self.training_log], **extra)

    def open_envelope(self, state: Any) -> dict[str, Any]:
        """Validate a checkpoint of :meth:`envelope`; restore the seed and the training log.

        Raises:
            MethodError: not a checkpoint of this method in this format.
        """
        state = checkpoints.open_envelope(state, "weights", self.name,
                                          f"delete it and retrain (`vprbench train {self.name}`)")
        if state.get("method") != self.name:
            raise MethodError(f"method {self.name!r}: not a {self.name} checkpoint (it names no method); delete it "
                              f"and retrain (`vprbench train {self.name}`)")
        self.seed = int(state["seed"])
        self.training_log = [dict(row) for row in state.get("training_log", [])]
        return state
