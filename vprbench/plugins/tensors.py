"""Frames ↔ tensors and batched, gradient-free inference shared by the torch-based methods."""
from __future__ import annotations

import warnings
from typing import Callable

import numpy as np
import torch

from vprbench.progress import progress


def frames_to_tensor(
    frames: np.ndarray,
    device: str | torch.device = "cpu",
    *,
    value_range: tuple[float, float] = (-1.0, 1.0),
    mean: tuple[float, ...] | None = None,
    std: tuple[float, ...] | None = None,
    channels_last: bool = False,
) -> torch.Tensor:
    """Convert uint8 frames to a float32 batch.

    Args:
        frames: ``(N, H, W, C)`` uint8.
        value_range: pixel 0 maps to ``value_range[0]`` and 255 to ``value_range[1]``; ignored
            when ``mean``/``std`` are given (then pixels are scaled to [0, 1] and standardised
            per channel, the ImageNet convention).
        channels_last: return the ``torch.channels_last`` memory format (faster convolutions on
            CPU and on tensor cores).

    Returns:
        ``(N, C, H, W)`` float32 tensor on ``device``.
    """
    with warnings.catch_warnings():  # read-only shared frames: only read here, .float() copies before any write
        warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
        x = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    x = x.permute(0, 3, 1, 2).float().div_(255.0)
    if mean is not None and std is not None:
        m = torch.tensor(mean, device=x.device).view(1, -1, 1, 1)
        s = torch.tensor(std, device=x.device).view(1, -1, 1, 1)
        x = (x - m) / s
    else:
        lo, hi = value_range
        x = x.mul_(hi - lo).add_(lo)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    else:
        x = x.contiguous()
    return x


@torch.no_grad()
def batched_inference(
    fn: Callable[[torch.Tensor], torch.Tensor],
    frames: np.ndarray,
    *,
    batch_size: int,
    to_tensor: Callable[[np.ndarray], torch.Tensor],
    desc: str | None = None,
) -> np.ndarray:
    """Apply ``fn`` to frames in batches under ``torch.no_grad``.

    Args:
        fn: maps an ``(B, C, H, W)`` batch to ``(B, D)`` (or anything that flattens to it).
        frames: ``(N, H, W, C)`` uint8.
        to_tensor: converts a uint8 slice of frames to the model's input batch.
        desc: progress-bar label; no bar when ``None`` or for a single batch.

    Returns:
        ``(N, D)`` float32 numpy array.
    """
    out = []
    starts = range(0, len(frames), batch_size)
    bar = progress(starts, desc=desc, unit="batch", leave=False, disable=desc is None or len(starts) <= 1)
    for start in bar:
        y = fn(to_tensor(frames[start : start + batch_size]))
        out.append(y.reshape(y.shape[0], -1).float().cpu().numpy())
    if not out:
        return np.zeros((0, 0), np.float32)
    return np.concatenate(out).astype(np.float32, copy=False)


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"`` (CUDA if available, else CPU).

    Raises:
        ConfigError: CUDA is missing, or GPU ``N`` does not exist (names the GPUs there are).
    """
    from vprbench.errors import ConfigError

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        raise ConfigError(f"--device {device}: not a device; use cpu, cuda, cuda:N or auto") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"--device {device}: CUDA is not available on this machine; use --device cpu (or auto)")
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise ConfigError(f"--device {device}: this machine has {count} GPU(s) (cuda:0…cuda:{count - 1}); "
                              "pick one of them or use --device cuda")
    elif dev.type != "cpu":
        raise ConfigError(f"--device {device}: only cpu and cuda devices are supported; use cpu, cuda, cuda:N or auto")
    return dev
