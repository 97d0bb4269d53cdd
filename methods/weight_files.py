"""Where a method's weight files come from: the torch hub cache path of a URL, and a reachability
probe that lets an offline machine fail in seconds instead of hanging in ``urlopen`` (used by the
ImageNet CNNs, :mod:`.cnn_features`, and the published VPR models, :mod:`.vpr_pretrained`)."""
from __future__ import annotations

import os
import threading
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urlparse

import torch

#: Seconds the reachability probe may take before the weights count as unavailable.
PROBE_TIMEOUT_S = 5.0


def hub_checkpoint_path(url: str) -> Path:
    """Where torch hub caches ``url``: ``torch.hub.get_dir()/checkpoints/<file name>``."""
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(urlparse(url).path)


def url_reachable(url: str, timeout_s: float = PROBE_TIMEOUT_S) -> bool:
    """Whether the server of ``url`` answers a ``HEAD`` request within ``timeout_s`` seconds.

    An HTTP error status counts as an answer (the download itself then reports it). The request
    runs in a daemon thread because ``urlopen``'s timeout does not cover DNS resolution, which can
    stall for long on a machine without network.
    """
    result: list[bool] = []

    def probe() -> None:
        try:
            with urllib.request.urlopen(urllib.request.Request(url, method="HEAD"), timeout=timeout_s):
                result.append(True)
        except urllib.error.HTTPError:  # the server answered, e.g. 405 for HEAD
            result.append(True)
        except Exception:  # noqa: BLE001 - any failure means "not reachable"
            result.append(False)

    thread = threading.Thread(target=probe, daemon=True, name="vprbench-url-probe")
    thread.start()
    thread.join(timeout_s)
    return bool(result and result[0])
