"""How much memory the tiled SeqSLAM (:mod:`.seqslam_tiled`) needs, and the chunk it picks for a budget.

Memory model (bytes; :func:`estimate_bytes`): the slab ``4·(N_ref + pad)·(chunk + ds)`` plus the
largest of the distance temporaries (``4·k·N_ref·chunk``, k = 4 for l2, 3 for l1/cosine), one
chunk of ``D`` with the contrast's float64 column block, and the search's ``8·(N_ref + 1)·block``.
It grows with N_ref and never with N_query: 30000 references at chunk 1024 need about 0.65 GB;
:func:`plan` spends what is left of 80% of ``memory_mb`` on kept chunks (``keep``), never more.
Every chunk kept is one chunk of ``D`` and its contrast that pass 2 need not compute again; the
default budget (:func:`machine_memory_mb`) is half the memory the machine has available, at most
2 GiB for all the cells scored at once (``--jobs`` workers share it), at least 1 GiB per cell.

A torch device (``device="cuda"``) runs the same steps with torch: distances, enhancement and
search stay on the device and only per-query results come back. Torch on CPU equals the NumPy path
bit for bit; on a GPU the matrix products and the float64 cumulative sums round differently, so
the device is part of a result's identity (as the design's invariant 4 says).
"""
from __future__ import annotations




import math
import os

from vprbench.errors import ConfigError
from vprbench.scoring.matching import SeqSLAMConfig


CHUNK = 1024  # pairwise_distances' query block: the same blocks give the dense path's bytes


DEFAULT_MEMORY_MB = 1024  # the budget's floor, and the whole budget where available memory is unknown


MACHINE_FRACTION = 0.5  # of the memory available when a cell starts


DEFAULT_CAP_MB = 2048  # the most the cells scored at once take by default, all together


# N_ref × chunk float32 buffers alive while one chunk of D is computed (the result included).
DIST_BUFFERS = {"l1": 3, "l2": 4, "cosine": 3, None: 1}


def distance_buffers(metric: str | None) -> int:
    """:data:`DIST_BUFFERS`, where the compiled ``l1`` kernel writes its result and needs nothing else."""
    if metric == "l1":
        from vprbench.scoring.distances import l1_kernel_enabled

        if l1_kernel_enabled():
            return 1
    return DIST_BUFFERS[metric]


CONTRAST_BLOCK = 64  # columns per float64 block in local_contrast (its default)


def machine_memory_mb(meminfo: str = "/proc/meminfo", workers: int = 1) -> tuple[float, str]:
    """The default budget of the tiled matcher, in MiB, and a phrase saying where it came from.

    Half of the memory available now (``MemAvailable`` in ``/proc/meminfo``; elsewhere the free
    physical pages), at most :data:`DEFAULT_CAP_MB`, shared by the ``workers`` processes that score
    cells at once (``--jobs``), and never below :data:`DEFAULT_MEMORY_MB` per cell, which is also
    the budget where the available memory cannot be read. Above the cap, a kept chunk saves one
    distance block's recomputation, a few percent of a cell's time, for ``4·N_ref·1024`` bytes.
    """
    workers = max(int(workers), 1)
    avail = None
    try:
        with open(meminfo) as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return float(DEFAULT_MEMORY_MB), f"{DEFAULT_MEMORY_MB} MiB: this machine's available memory is unknown"
    budget = max(float(DEFAULT_MEMORY_MB), min(MACHINE_FRACTION * avail / 2**20, DEFAULT_CAP_MB) / workers)
    shared = f", shared by {workers} workers" if workers > 1 else ""
    return budget, (f"{MACHINE_FRACTION:.0%} of the {avail / 2**30:.1f} GiB available, at most {DEFAULT_CAP_MB} MiB"
                    f"{shared}, at least {DEFAULT_MEMORY_MB} MiB")


def estimate_bytes(n_ref: int, config: SeqSLAMConfig, chunk: int, search_block: int, metric: str | None = None) -> int:
    """Peak extra memory of :func:`seqslam_tiled` in bytes (module docstring); ``metric=None``: views of a D."""
    pad = int(config.moves().max()) + 1
    slab = 4 * (n_ref + pad) * (chunk + config.even_ds)
    dist = 4 * distance_buffers(metric) * n_ref * chunk
    contrast = 4 * n_ref * chunk + 8 * 8 * (n_ref + 1) * min(CONTRAST_BLOCK, chunk)
    search = 8 * (n_ref + 1) * search_block
    return slab + max(dist, contrast, search)


def plan(n_ref: int, config: SeqSLAMConfig | None = None, *, memory_mb: float = DEFAULT_MEMORY_MB,
         metric: str | None = None, torch_device: bool = False, n_query: int | None = None) -> dict[str, int]:
    """The largest chunk (1024, 512, … 8 queries) whose estimate fits ``memory_mb`` MiB.

    Returns ``{"chunk", "search_block", "keep", "bytes"}``. The NumPy search keeps
    ``config.block_size`` (256: its cache-friendly width); a torch device searches a whole chunk at
    once. ``keep``: pass-1 chunks held for pass 2 within 80% of the budget (at least 1; with
    ``n_query``, at most the number of chunks).

    Raises:
        ConfigError: not even 8 queries at a time fit (names the memory needed).
    """
    config = config or SeqSLAMConfig()
    for chunk in (1024, 512, 256, 128, 64, 32, 16, 8):
        block = max(chunk, config.block_size) if torch_device else min(chunk, config.block_size)
        need = estimate_bytes(n_ref, config, chunk, block, metric)
        if need <= memory_mb * 2**20:
            one = 4 * n_ref * chunk
            keep = max(1, int((0.8 * memory_mb * 2**20 - need) // one) + 1) if one else 1
            if n_query is not None:
                keep = min(keep, max(1, -(-n_query // chunk)))
            return {"chunk": chunk, "search_block": block, "keep": keep, "bytes": need + (keep - 1) * one}
    need = estimate_bytes(n_ref, config, 8, 8, metric) / 2**20
    raise ConfigError(f"matcher.memory_mb={memory_mb:g} is too small for SeqSLAM over {n_ref} references: the tiled "
                      f"search needs about {need:.0f} MiB even 8 queries at a time; raise it "
                      f"(--set matcher.memory_mb={math.ceil(need) + 1}) or leave it unset (from the machine)")
