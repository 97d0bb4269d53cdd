"""``cnn-gem`` — a small CNN trained here with the place term only (issue 19's conventional baseline).

* :mod:`.config` — :class:`PlaceCNNConfig`, the ``quick`` / ``standard`` / ``paper`` profiles and
  what chose each default;
* :mod:`.model` — the conv trunk and the GeM / NetVLAD heads;
* :mod:`.method` — :class:`PlaceCNNMethod`, the :class:`~vprbench.Method` (fit, describe, checkpoints).

The loss and the P×K batches are :mod:`vprbench.methods.place_loss`, shared with MDFL's place term.
"""

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'cnn-gem': {"summary": 'Small CNN + GeM head trained here with the multi-similarity place loss only (no decoder, capsules or GAN).', "learned": True, "weights": None},
}
from .config import PROFILES, PlaceCNNConfig
from .method import PlaceCNNMethod

__all__ = ["PROFILES", "PlaceCNNConfig", "PlaceCNNMethod"]
