"""SeqSLAM in tiles on a held ``D[ref, query]`` (the tests' way into the tiled passes: the engine
streams its columns from the descriptors, :func:`vprbench.scoring.seqslam_tiled.seqslam_from_descriptors`)."""
from __future__ import annotations

from typing import Any

import numpy as np

from vprbench.scoring.matching import MatchResult, SeqSLAMConfig
from vprbench.scoring.seqslam_tiled import CHUNK, seqslam_tiled


def seqslam_from_matrix(D: np.ndarray, config: SeqSLAMConfig | None = None, *, chunk: int = CHUNK, keep: int = 1,
                        device: Any = None, info: dict | None = None) -> MatchResult:
    """SeqSLAM on a held or memory-mapped ``D[ref, query]`` without its enhanced copy.

    Equal to ``seqslam(D, config)`` bit for bit with ``device=None`` (NumPy) or a CPU torch device.
    """
    if device is None:
        return seqslam_tiled(lambda a, b: D[:, a:b], D.shape[0], D.shape[1], config, chunk=chunk, keep=keep, info=info)
    import torch

    dev = torch.device(device)

    def columns(a: int, b: int):
        return torch.from_numpy(np.ascontiguousarray(D[:, a:b])).to(dev)
    with torch.no_grad():
        return seqslam_tiled(columns, D.shape[0], D.shape[1], config, chunk=chunk, keep=keep,
                             search_block=max(chunk, (config or SeqSLAMConfig()).block_size), device=dev, info=info)
