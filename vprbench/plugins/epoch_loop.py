"""The epoch loop shared by learned methods (MDFL, BiGAN): seeds, progress, logs, resumable checkpoints.

A method supplies ``epoch_fn(epoch, generator) -> dict`` that trains one epoch and returns the
epoch's mean loss terms and health measures. :class:`EpochLoop` runs it ``epochs`` times with

* determinism: before epoch ``e`` the torch RNG is seeded with ``(seed, e)`` and ``generator`` (for
  shuffling) likewise, so a resumed training gives bit-identical weights to an uninterrupted one
  on CPU;
* a progress bar over epochs and one log line per epoch with every term;
* a checkpoint after every epoch (``checkpoint_dir/partial.pt``, written atomically) holding
  module and optimiser states and the log; a restarted loop with the same ``fingerprint`` resumes
  after the last finished epoch.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import torch
from vprbench.progress import progress, say
from vprbench.store.atomic import atomic_write
from vprbench.store.checkpoints import checkpoint_bytes, envelope, load_checkpoint, open_envelope

EpochFn = Callable[[int, torch.Generator], dict[str, float]]


def epoch_seed(seed: int, epoch: int) -> int:
    return (int(seed) * 1_000_003 + int(epoch)) % (2**63 - 1)


def minibatches(n: int, batch_size: int, generator: torch.Generator, *, drop_last: bool = True) -> Iterator[torch.Tensor]:
    """Random index batches over ``range(n)`` (a fresh permutation each call)."""
    perm = torch.randperm(n, generator=generator)
    stop = n - n % batch_size if drop_last and n >= batch_size else n
    for start in range(0, stop, batch_size):
        yield perm[start : start + batch_size]


def fused_if_supported(device: torch.device | str) -> dict[str, bool]:
    """Optimiser keywords for torch's fused Adam where it has the kernel (CPU, CUDA): ``{"fused":
    True}``, else ``{}``. One pass over all parameters instead of a dozen small ops per tensor —
    the same update; 5× faster on MDFL's 1.3 M generator parameters (11 → 2 ms per step, 1 thread)."""
    return {"fused": True} if torch.device(device).type in ("cpu", "cuda") else {}


class MeanMeter:
    """Running means of named scalars over an epoch's batches."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def add(self, **values: float) -> None:
        for k, v in values.items():
            v = float(v.detach()) if isinstance(v, torch.Tensor) else float(v)
            self.sums[k] = self.sums.get(k, 0.0) + v
            self.counts[k] = self.counts.get(k, 0) + 1

    def means(self) -> dict[str, float]:
        return {k: self.sums[k] / self.counts[k] for k in self.sums}


class EpochLoop:
    """Run a method's epochs with seeding, logging and resumable checkpoints.

    Args:
        name: label for the progress bar and log lines (e.g. ``"mdfl"``).
        modules: the ``nn.Module`` objects whose weights are checkpointed.
        optimizers: the optimisers whose states are checkpointed.
        epochs: number of epochs.
        seed: base seed.
        checkpoint_dir: where ``partial.pt`` goes; ``None`` disables resuming.
        fingerprint: identity of the training (config + data); a partial checkpoint with another
            fingerprint is ignored.
    """

    def __init__(
        self,
        name: str,
        *,
        modules: dict[str, torch.nn.Module],
        optimizers: dict[str, torch.optim.Optimizer],
        epochs: int,
        seed: int,
        checkpoint_dir: Path | None = None,
        fingerprint: str = "",
        verbose: bool = True,
    ) -> None:
        self.name = name
        self.modules = modules
        self.optimizers = optimizers
        self.epochs = int(epochs)
        self.seed = int(seed)
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir is not None else None
        self.fingerprint = fingerprint
        self.verbose = verbose
        self.log: list[dict[str, float]] = []
        #: Wall time of the epochs a resumed loop took over from its partial checkpoint (s).
        self.resumed_seconds = 0.0

    @property
    def partial_path(self) -> Path | None:
        return self.checkpoint_dir / "partial.pt" if self.checkpoint_dir is not None else None

    def _resume(self) -> int:
        path = self.partial_path
        if path is None or not path.is_file():
            return 0
        try:
            state = open_envelope(load_checkpoint(path), "partial", self.name, "")  # weights only: runs nothing
        except Exception as exc:  # noqa: BLE001 - a damaged file: report, remove, start again
            say(f"[{self.name}] partial checkpoint {path} is damaged ({type(exc).__name__}); training from epoch 1")
            path.unlink(missing_ok=True)
            return 0
        if state.get("fingerprint") != self.fingerprint:
            return 0
        for k, m in self.modules.items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.log = list(state["log"])
        self.resumed_seconds = float(sum(row.get("seconds", 0.0) for row in self.log))
        done = int(state["epochs_done"])
        if self.verbose and done:
            say(f"[{self.name}] resuming after epoch {done}/{self.epochs} from {path}")
        return done

    def _save(self, epochs_done: int) -> None:
        path = self.partial_path
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        state = envelope("partial", self.name, fingerprint=self.fingerprint, epochs_done=epochs_done,
                         modules={k: m.state_dict() for k, m in self.modules.items()},
                         optimizers={k: o.state_dict() for k, o in self.optimizers.items()}, log=self.log)
        data = checkpoint_bytes(state, f"{self.name} (partial checkpoint)")
        with atomic_write(path) as fh:  # a unique temporary name: concurrent trainings never collide
            fh.write(data)

    def run(self, epoch_fn: EpochFn) -> list[dict[str, float]]:
        """Train the remaining epochs; returns the log (one dict per epoch, ``epoch`` 1-based)."""
        start = self._resume()
        bar = progress(range(start, self.epochs), desc=f"train {self.name}", unit="epoch",
                   initial=start, total=self.epochs, disable=not self.verbose)
        for epoch in bar:
            torch.manual_seed(epoch_seed(self.seed, epoch))
            np.random.seed(epoch_seed(self.seed, epoch) % 2**32)
            generator = torch.Generator().manual_seed(epoch_seed(self.seed, epoch))
            for m in self.modules.values():
                m.train()
            t0 = time.perf_counter()
            values = epoch_fn(epoch, generator)
            bad = [k for k, v in values.items() if not math.isfinite(v)]
            row = {"epoch": epoch + 1, **values, "seconds": time.perf_counter() - t0}
            self.log.append(row)
            if self.verbose:
                terms = "  ".join(f"{k}={v:.4g}" for k, v in values.items())
                say(f"[{self.name}] epoch {epoch + 1}/{self.epochs}  {terms}")
            if bad:
                raise FloatingPointError(
                    f"{self.name}: training diverged at epoch {epoch + 1} ({', '.join(bad)} not finite); "
                    "lower the learning rate or check the input frames"
                )
            self._save(epoch + 1)
        for m in self.modules.values():
            m.eval()
        return self.log

    def clear(self) -> None:
        """Remove the partial checkpoint once the final one is stored."""
        discard_partial(self.checkpoint_dir)


def discard_partial(checkpoint_dir: Path | None) -> None:
    """Remove a training's partial checkpoint (``checkpoint_dir/partial.pt``), if any: called once
    the final checkpoint is safely stored. The file name is this module's business alone."""
    if checkpoint_dir is not None:
        (Path(checkpoint_dir) / "partial.pt").unlink(missing_ok=True)
