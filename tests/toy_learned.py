"""A tiny learned plugin for the fault-injection tests: a linear layer trained with the shared
epoch loop (so it checkpoints per epoch and resumes), small enough to train in a second.

``TOY_INTERRUPT_AT=E`` sends this process a SIGINT at the start of epoch ``E`` (0-based), as a
Ctrl-C would; ``toy-learned.sleep`` adds seconds per epoch (to measure resumed fit times).
"""
import os
import signal
import time
from dataclasses import dataclass

import numpy as np
import torch

from vprbench import Method, register_method
from vprbench.plugins.method import FitReport
from vprbench.plugins.epoch_loop import EpochLoop

SIZE = (16, 8)
N_IN = SIZE[0] * SIZE[1] * 3


@dataclass
class ToyConfig:
    epochs: int = 4
    sleep: float = 0.0


@register_method("toy-learned")
class ToyLearned(Method):
    """Linear projection of raw pixels, trained a few epochs (test plugin)."""

    learned = True
    metric = "l2"
    config_class = ToyConfig

    @property
    def input_size(self):
        return SIZE

    def _net(self) -> torch.nn.Linear:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            return torch.nn.Linear(N_IN, 8)

    @staticmethod
    def _x(frames: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(frames.reshape(len(frames), -1).astype(np.float32) / 255.0)

    def fit(self, train, workdir=None):
        self.net = self._net()
        opt = torch.optim.SGD(self.net.parameters(), lr=0.05)
        x = self._x(train.frames)

        def epoch_fn(epoch, generator):
            if os.environ.get("TOY_INTERRUPT_AT") == str(epoch):
                signal.raise_signal(signal.SIGINT)
            time.sleep(self.config.sleep)
            loss = ((self.net(x) - x[:, :8]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            return {"loss": float(loss.detach())}

        loop = EpochLoop("toy-learned", modules={"net": self.net}, optimizers={"opt": opt},
                         epochs=self.config.epochs, seed=self.seed, checkpoint_dir=workdir,
                         fingerprint=self.training_fingerprint(), verbose=False)
        self.training_log = loop.run(epoch_fn)
        return FitReport(list(self.training_log), loop.resumed_seconds)

    def describe(self, frames):
        with torch.no_grad():
            return self.net(self._x(frames)).numpy()

    def state_dict(self):
        return {"net": self.net.state_dict()}

    def load_state_dict(self, state):
        self.net = self._net()
        self.net.load_state_dict(state["net"])
