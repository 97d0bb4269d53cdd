"""What a training step costs and what this machine could do at best, measured in one process.

Used by ``test_training_throughput.py``; also runnable on its own to print the figures::

    OMP_NUM_THREADS=1 python tests/benchmarks/training_limits.py          # 1 thread
    python tests/benchmarks/training_limits.py --threads 2
    python tests/benchmarks/training_limits.py --threads 1 --clock cpu    # on a machine other jobs load

* :func:`flops_per_sample` — floating-point operations of one training step (every forward and
  backward of every module, optimiser excluded) counted by ``torch.utils.flop_counter``, divided by
  the batch size. It counts matmuls and convolutions (the arithmetic that matters here), not the
  element-wise work of norms, activations and the capsule routing, which is memory-bound.
* :func:`machine_gflops` — measured float32 FLOP/s of a large square matmul and of a convolution of
  the model's own shape (the stem's 32→64 4×4 stride-2 convolution on 32×32 maps, batch 64, the
  largest layer of both models), forward only: what this CPU sustains on dense kernels at this
  thread count. The *limit* of a method is that rate over its FLOPs per sample (samples/s); the
  benchmark reports the fraction of it reached.
* :func:`conv_backward_gflops` — the same convolution's backward rate, printed beside it (the
  backward passes are about ⅔ of a step's FLOPs and run slower); the limit stays the forward
  rate.
"""
from __future__ import annotations

import argparse
import time
from typing import Callable

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

BATCH = 64


#: The clock of :func:`best_seconds`: wall time, or the process's CPU time (``--clock cpu``), which a
#: machine loaded by other jobs disturbs far less (at one thread the two agree on an idle machine).
CLOCK = {"clock": time.perf_counter}


def best_seconds(fn: Callable[[], object], repeats: int = 5, warmup: int = 2) -> float:
    """Fastest of ``repeats`` timed runs of ``fn`` (the least-disturbed one on a shared machine)."""
    clock = CLOCK["clock"]
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def machine_gflops(n: int = 2048) -> dict[str, float]:
    """Measured GFLOP/s at the current thread count: ``matmul`` (``n×n`` float32) and ``conv``
    (the models' largest convolution, channels-last, forward)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    mm = 2 * n**3 / best_seconds(lambda: a @ b) / 1e9
    conv = torch.nn.Conv2d(32, 64, 4, stride=2, padding=1).to(memory_format=torch.channels_last)
    x = torch.randn(BATCH, 32, 32, 32).contiguous(memory_format=torch.channels_last)
    flops = 2 * BATCH * 16 * 16 * 64 * 32 * 16
    with torch.no_grad():
        cv = flops / best_seconds(lambda: conv(x), repeats=10) / 1e9
    return {"matmul": mm, "conv": cv}


def conv_backward_gflops() -> float:
    """Measured GFLOP/s of the same convolution's backward (input and weight gradients, twice the
    forward's FLOPs) at the current thread count: what oneDNN's backward kernels sustain beside
    the forward rate of :func:`machine_gflops`. Printed beside the limit, never part of it."""
    conv = torch.nn.Conv2d(32, 64, 4, stride=2, padding=1).to(memory_format=torch.channels_last)
    x = torch.randn(BATCH, 32, 32, 32).contiguous(memory_format=torch.channels_last).requires_grad_()
    grad = torch.randn(BATCH, 64, 16, 16).contiguous(memory_format=torch.channels_last)
    y = conv(x)
    flops = 2 * 2 * BATCH * 16 * 16 * 64 * 32 * 16
    return flops / best_seconds(lambda: torch.autograd.grad(y, [x, conv.weight], grad, retain_graph=True),
                                repeats=10) / 1e9


def flops_per_sample(step: Callable[[], object], batch: int = BATCH) -> float:
    """FLOPs of one call of ``step`` (a whole training step) per sample of its batch."""
    with FlopCounterMode(display=False) as counter:
        step()
    return counter.get_total_flops() / batch


def mdfl_step(seed: int = 0) -> tuple[Callable[[], object], int]:
    """One MDFL training step (the default config, 4 conditions) on a fixed batch, as ``fit`` runs it."""
    from vprbench.methods.mdfl import MDFL
    from vprbench.methods.mdfl.objective import as_training_tensors
    from vprbench.methods.mdfl.trainer import Trainer

    method = MDFL({}, seed=seed)
    method._build(4)
    trainer = Trainer(method.net, method.config, torch.device("cpu"))
    frames = np.random.default_rng(seed).integers(0, 256, (BATCH, 64, 64, 3), dtype=np.uint8)
    frames_t, labels_t = as_training_tensors(frames, np.arange(BATCH) % 4)
    generator = torch.Generator().manual_seed(seed)

    def step() -> object:  # an epoch of one batch: the batch conversion included
        return trainer.epoch(frames_t, labels_t, generator)

    return step, BATCH


def bigan_step(seed: int = 0) -> tuple[Callable[[], object], int]:
    """One BiGAN training step (the ``quick`` profile) on a fixed batch, as ``fit`` runs it (fused Adam,
    channels-last networks and batch)."""
    from vprbench import create_method
    from vprbench.methods.bigan.model import sample_prior
    from vprbench.methods.bigan.objective import alternating_step
    from vprbench.plugins.epoch_loop import fused_if_supported

    method = create_method("bigan", {}, seed=seed)
    cfg = method.cfg
    nets = method._build()
    enc, gen, disc = nets["encoder"], nets["generator"], nets["discriminator"]
    adam = dict(lr=cfg["lr"], betas=cfg["betas"], weight_decay=cfg["weight_decay"], **fused_if_supported("cpu"))
    opt_d = torch.optim.Adam(disc.parameters(), **adam)
    opt_eg = torch.optim.Adam([*enc.parameters(), *gen.parameters()], **adam)
    pixels = torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (BATCH, 64, 64, 3), dtype=np.uint8))

    def step() -> object:
        x = pixels.permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
        z = sample_prior(BATCH, cfg["latent_dim"], cfg["prior"])
        return alternating_step(enc, gen, disc, opt_d, opt_eg, x, z, cfg["loss"])

    return step, BATCH


STEPS = {"mdfl": mdfl_step, "bigan": bigan_step}


def throughput(name: str, repeats: int = 5) -> dict[str, float]:
    """Samples/s of ``name``'s training step beside its limit, at the current thread count."""
    step, batch = STEPS[name]()
    step()  # first call allocates
    flops = flops_per_sample(step, batch)
    seconds = best_seconds(step, repeats=repeats, warmup=1)
    machine = machine_gflops()
    best = max(machine.values())
    samples = batch / seconds
    return {"threads": torch.get_num_threads(), "mflop_per_sample": flops / 1e6, "step_seconds": seconds,
            "samples_per_s": samples, "machine_gflops_matmul": machine["matmul"],
            "machine_gflops_conv": machine["conv"], "limit_samples_per_s": best * 1e9 / flops,
            "fraction_of_limit": samples * flops / (best * 1e9), "achieved_gflops": samples * flops / 1e9}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as set)")
    p.add_argument("--methods", default="mdfl,bigan")
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="time with the wall clock, or the process's CPU time (steadier on a loaded machine)")
    args = p.parse_args()
    if args.clock == "cpu":
        CLOCK["clock"] = time.process_time
    if args.threads:
        torch.set_num_threads(args.threads)
    for name in args.methods.split(","):
        r = throughput(name)
        bwd = conv_backward_gflops()
        print(f"{name}: {r['mflop_per_sample']:.0f} MFLOP/sample, {r['samples_per_s']:.1f} samples/s "
              f"({r['step_seconds'] * 1000:.0f} ms/step of {BATCH}) at {r['threads']} thread(s); machine "
              f"{r['machine_gflops_matmul']:.1f} GFLOP/s matmul, {r['machine_gflops_conv']:.1f} conv; limit "
              f"{r['limit_samples_per_s']:.0f} samples/s; fraction {r['fraction_of_limit']:.2f} (conv backward "
              f"{bwd:.1f} GFLOP/s, {bwd / r['machine_gflops_conv']:.2f} of its forward)", flush=True)


if __name__ == "__main__":
    main()
