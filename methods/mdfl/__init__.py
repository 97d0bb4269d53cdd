"""MDFL — the paper's multi-domain feature learning method (section III), registered as ``mdfl``.

Modules, in the paper's order:

* :mod:`.capsules` — the VLAD-like capsule layer, Eq. 2–5, with dynamic routing;
* :mod:`.model` — encoder ``p_θ`` (stem → capsules → ``z = [z_G, z_C]``), condition classifier,
  decoder ``q_φ`` and discriminator ``D_ω`` of Fig. 3;
* :mod:`.objective` — the loss terms and joint loss of Eq. 8, 9, 12, 14, routed per term;
* :mod:`.trainer` — the alternating optimisation (discriminator step, joint step) over epochs;
* :mod:`.adversary` — beyond the paper: the condition adversary on ``z_G`` (gradient reversal);
* :mod:`.config` — :class:`MDFLConfig` and the ``quick`` / ``paper`` training profiles;
* :mod:`.method` — :class:`MDFL`, the :class:`~vprbench.Method` (fit, describe, checkpoints).
"""

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'mdfl': {"summary": 'Multi-domain feature learning (capsule VLAD encoder + feature separation); descriptor ``z_G``.', "learned": True, "weights": None},
}
from .config import PROFILES, MDFLConfig
from .method import MDFL

__all__ = ["MDFL", "MDFLConfig", "PROFILES"]
